"""V1's press of a part too tilted to re-pick, with a face qualifying by its
long side alone (``Misplaced::face_fits_slot``: its longer in-plane extent
at least 0.75 of the slot footprint's longer side), against the check on
both sides (0be277f), on the whole scenario suite: 40 rows of 20 piles
(seeds 3000-3019), paired per pile. Slots filled, presses and corrections
per bin.

Reads ../scenario-suite-2026-12-25d (before: both sides) and
../scenario-suite-2026-12-25e (after: the long side only); writes
compare.json, COMPARE.md, compare.png and corrections.png here.

    python bench/results/press-long-side-2026-12-25/compare.py
"""

import json
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
BEFORE = HERE.parent / "scenario-suite-2026-12-25d"
AFTER = HERE.parent / "scenario-suite-2026-12-25e"
sys.path.insert(0, str(ROOT / "scripts"))
from scenario_suite import (  # noqa: E402  (the suite's own)
    corrections_plot,
    paired_md_end,
    paired_md_start,
    paired_plot,
    paired_suite_row,
    paired_summary,
    run_name,
    suite_rows,
)


def presses(run_dir: pathlib.Path, f: str) -> int:
    return json.loads((run_dir / "runs" / f).read_text())["failures"].get("pressed_tilted", 0)


def main() -> int:
    before, after = suite_rows(BEFORE), suite_rows(AFTER)
    rows, diffs = [], []
    for k in sorted(before):
        row, d = paired_suite_row(k, BEFORE, AFTER, before[k], after[k])
        diffs += d
        f = f"{run_name(k)}.json"
        rows.append(row | {"presses_before": presses(BEFORE, f), "presses_after": presses(AFTER, f)})
    changed = [r for r in rows if r["piles_up"] or r["piles_down"]]
    summary = paired_summary(rows, diffs) | {
        "rows_changed": len(changed),
        "presses_before": sum(r["presses_before"] for r in rows),
        "presses_after": sum(r["presses_after"] for r in rows),
    }
    (HERE / "compare.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    s = summary
    md = [
        "# The press's face check on the long side only against both sides (0be277f): the whole suite, "
        "20 piles per row",
        "",
        "Command: `python bench/results/press-long-side-2026-12-25/compare.py` (inputs: "
        "`bench/results/scenario-suite-2026-12-25{d,e}/`).",
        "",
        f"Slots filled, paired piles: {s['paired_piles']}; {s['piles_up']} up, {s['piles_down']} down "
        f"(in {s['rows_changed']} rows); mean change {s['mean_change_points']:+.2f} points, 95 % interval "
        f"[{s['mean_change_ci95_points'][0]:+.2f}, {s['mean_change_ci95_points'][1]:+.2f}]. Rows meeting the targets: "
        f"{s['rows_met_before']} before, "
        f"{s['rows_met_after']} after. Presses: {s['presses_before']} before, {s['presses_after']} after "
        "(800 bins each).",
        "",
        "| scenario | noise | mask | slots before | slots after | piles up / down | presses before -> after | "
        "corrections/bin before -> after | target before -> after |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            paired_md_start(r)
            + f"{r['after']:.3f} ± {r['after_ci95']:.3f} | {r['piles_up']} / {r['piles_down']} | "
            f"{r['presses_before']} -> {r['presses_after']} | "
            + paired_md_end(r)
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    paired_plot(
        rows,
        HERE / "compare.png",
        "slots filled, face check on the long side only",
        "the whole suite (blue low, red high noise; o mask, s no mask)",
        label=True,
        xlabel="slots filled, face check on both sides (0be277f)",
    )
    corrections_plot(
        rows,
        HERE / "corrections.png",
        "corrections per bin, both sides (0be277f)",
        "corrections per bin, the long side only",
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
