"""The double-lift carry (6b09675, reverted in f92e963) against main before it
(bench/results/scenario-suite-2026-12-24g/): V1 on the whole scenario suite,
20 piles per row (seeds 3000-3019), slots filled with the 95 % intervals the
suite reports, and the per-pile paired differences. Reads suite.json and
runs/ here (the carry), gentle-8-rows.json (the gentler variant, 8 rows)
and the -24g suite; writes compare.json, COMPARE.md and compare.png here.

    python bench/results/double-lift-carry-2026-12-25/compare.py
"""

import json
import pathlib
import sys

from tightpack.evaluation import interval95

HERE = pathlib.Path(__file__).resolve().parent
BEFORE = HERE.parent / "scenario-suite-2026-12-24g"
sys.path.insert(0, str(HERE.parents[2] / "scripts"))
from scenario_suite import paired_fields, paired_md_start, paired_plot, per_pile, run_name, suite_key  # noqa: E402


def main() -> int:
    before = {suite_key(r): r for r in json.loads((BEFORE / "suite.json").read_text())["rows"]}
    carry = {suite_key(r): r for r in json.loads((HERE / "suite.json").read_text())["rows"]}
    gentle = {suite_key(r): r for r in json.loads((HERE / "gentle-8-rows.json").read_text())["rows"]}
    rows, diffs = [], []
    for k, c in carry.items():
        b = before[k]
        pb = per_pile(BEFORE / "runs" / f"{run_name(k)}.json")
        pc = per_pile(HERE / "runs" / f"{run_name(k)}.json")
        d = [pc[seed] - pb[seed] for seed in pc]
        diffs += d
        rows.append(
            paired_fields(k, b, d)
            | {
                "carry": c["slots_filled_rate"],
                "carry_ci95": c["slots_ci95"],
                "gentle": gentle[k]["slots_filled_rate"] if k in gentle else None,
                "no_objects_seen_before": b["terminal"].get("no_objects_seen", 0),
                "no_objects_seen_carry": c["terminal"].get("no_objects_seen", 0),
            }
        )
    n = len(diffs)
    lo, hi = interval95(diffs)
    summary = {
        "paired_piles": n,
        "piles_up": sum(r["piles_up"] for r in rows),
        "piles_down": sum(r["piles_down"] for r in rows),
        "mean_change_points": 100 * (lo + hi) / 2,
        "mean_change_ci95_points": [100 * lo, 100 * hi],
        "rows_met_before": sum(bool(r["target_met"]) for r in before.values()),
        "rows_met_carry": sum(bool(r["target_met"]) for r in carry.values()),
    }
    (HERE / "compare.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    md = [
        "# The double-lift carry against main before it (V1, scenario suite, 20 piles per row)",
        "",
        "Command: `python bench/results/double-lift-carry-2026-12-25/compare.py` (inputs: this folder's suite run, "
        "`gentle-8-rows.json` and `bench/results/scenario-suite-2026-12-24g/`).",
        "",
        f"Paired piles: {n}; changed: {summary['piles_up']} up, {summary['piles_down']} down; mean change "
        f"{summary['mean_change_points']:+.2f} points, 95 % interval [{lo * 100:+.2f}, {hi * 100:+.2f}]. "
        f"Rows meeting the targets: {summary['rows_met_before']} before, {summary['rows_met_carry']} with the carry.",
        "",
        "| scenario | noise | mask | before | carry (drop at the centre) | gentle (8 rows) | piles up / down | `no_objects_seen` bins before -> carry |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        g = "" if r["gentle"] is None else f"{r['gentle']:.3f}"
        md.append(
            paired_md_start(r)
            + f"{r['carry']:.3f} ± {r['carry_ci95']:.3f} | {g} | {r['piles_up']} / {r['piles_down']} | "
            f"{r['no_objects_seen_before']} -> {r['no_objects_seen_carry']} |"
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    paired_plot(
        [dict(r, after=r["carry"], after_ci95=r["carry_ci95"]) for r in rows],
        HERE / "compare.png",
        "slots filled with the double-lift carry",
        "Double-lift carry: 40 suite rows (blue low, red high noise; o mask, s no mask)",
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
