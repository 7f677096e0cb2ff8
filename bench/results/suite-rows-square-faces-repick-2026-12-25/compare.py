"""V1 after 2dd55c0 (a near-square face turned by its edges; a face nearer
another height of its object than its slot's re-picked) against main
before it (bench/results/scenario-suite-2026-12-24g/): the 20 suite rows
whose code path changed (cube, mixed-three, sorted-soap-toothpaste,
soap-narrow-face, toothpaste-long; 20 piles each, seeds 3000-3019), paired
per pile, and the targets over all 40 rows (the other 20 rows run the same
code bit for bit, so their -24g results stand). ``edge-only/`` holds the
cube and mixed-three rows with the first change alone.

Reads runs/ and edge-only/ here (``examples/eval --json`` output, per-episode
``drags`` and ``placements`` removed) and the -24g suite; writes
compare.json, COMPARE.md and compare.png here.

    python bench/results/suite-rows-square-faces-repick-2026-12-25/compare.py
"""

import json
import pathlib
import sys

from tightpack.evaluation import interval95

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
BEFORE = HERE.parent / "scenario-suite-2026-12-24g"
sys.path.insert(0, str(ROOT / "scripts"))
from scenario_suite import paired_fields, paired_md_start, paired_plot, per_pile, run_name, suite_key, verdicts  # noqa: E402  (the suite's own)


def key_of(stem):
    scenario, noise, mask = stem.rsplit("-", 2)
    return (scenario, noise, mask == "mask")


def main() -> int:
    before_rows = json.loads((BEFORE / "suite.json").read_text())["rows"]
    before = {suite_key(r): r for r in before_rows}
    after_rows = [dict(r) for r in before_rows]
    by_after = {suite_key(r): r for r in after_rows}
    rows, diffs = [], []
    for path in sorted((HERE / "runs").glob("*.json")):
        k = key_of(path.stem)
        pb = per_pile(BEFORE / "runs" / f"{run_name(k)}.json")
        pa = per_pile(path)
        d = [pa[s] - pb[s] for s in sorted(pa)]
        diffs += d
        lo, hi = interval95(list(pa.values()))
        a = by_after[k]
        a.update(slots_filled_rate=(lo + hi) / 2, slots_ci95=(hi - lo) / 2)
        edge = HERE / "edge-only" / path.name
        ed = per_pile(edge) if edge.exists() else None
        rows.append(
            paired_fields(k, before[k], d)
            | {
                "after": a["slots_filled_rate"],
                "after_ci95": a["slots_ci95"],
                "edge_only": None if ed is None else sum(ed.values()) / len(ed),
            }
        )
    verdicts(after_rows)
    for r in rows:
        k = (r["scenario"], r["noise"], r["mask"])
        r["target_before"] = bool(before[k]["target_met"])
        r["target_after"] = bool(by_after[k]["target_met"])
        r["gap_to_mask_after"] = by_after[k].get("gap_to_mask")
    lo, hi = interval95(diffs)
    summary = {
        "paired_piles": len(diffs),
        "piles_up": sum(r["piles_up"] for r in rows),
        "piles_down": sum(r["piles_down"] for r in rows),
        "mean_change_points": 100 * (lo + hi) / 2,
        "mean_change_ci95_points": [100 * lo, 100 * hi],
        "rows_met_before": sum(bool(r["target_met"]) for r in before_rows),
        "rows_met_after": sum(bool(r["target_met"]) for r in after_rows),
    }
    (HERE / "compare.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    md = [
        "# V1 after 2dd55c0 against main before it (the 20 suite rows it changes, 20 piles each)",
        "",
        "Command: `python bench/results/suite-rows-square-faces-repick-2026-12-25/compare.py` (inputs: `runs/`, "
        "`edge-only/` and `bench/results/scenario-suite-2026-12-24g/`).",
        "",
        f"Paired piles: {summary['paired_piles']}; changed: {summary['piles_up']} up, {summary['piles_down']} down; "
        f"mean change {summary['mean_change_points']:+.2f} points, 95 % interval [{100 * lo:+.2f}, {100 * hi:+.2f}]. "
        f"Rows meeting the targets, all 40: {summary['rows_met_before']} before, {summary['rows_met_after']} after.",
        "",
        "| scenario | noise | mask | before (-24g) | after | edge yaw alone | piles up / down | target before -> after |",
        "|---|---|---|---|---|---|---|---|",
    ]
    verdict = {True: "met", False: "not met"}
    for r in rows:
        e = "" if r["edge_only"] is None else f"{r['edge_only']:.3f}"
        gap = "" if r["gap_to_mask_after"] is None else f" (gap {100 * r['gap_to_mask_after']:+.1f} pt)"
        md.append(
            paired_md_start(r)
            + f"{r['after']:.3f} ± {r['after_ci95']:.3f} | {e} | {r['piles_up']} / {r['piles_down']} | "
            f"{verdict[r['target_before']]} -> {verdict[r['target_after']]}{gap} |"
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    paired_plot(
        rows,
        HERE / "compare.png",
        "slots filled after 2dd55c0",
        "20 suite rows (blue low, red high noise; o mask, s no mask)",
        label=True,
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
