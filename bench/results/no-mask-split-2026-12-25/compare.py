"""V1 without instance masks after the split of merged top-face regions was
fixed (``perception::top_faces::split_by_slot``: parts and regions measured in
planar cells, not 3D voxels; the faces a region holds counted slot by slot,
against the faces' visible share), against the suite before it (7fa567e), on
the whole scenario suite: 40 rows
of 20 piles (seeds 3000-3019), paired per pile. The rows with the mask are
the same runs in both (the change acts only without the mask), so they show
no change by construction.

Reads ../scenario-suite-2026-12-25e (before) and ../scenario-suite-2026-12-25g
(after); writes compare.json, COMPARE.md, compare.png and corrections.png
here.

    python bench/results/no-mask-split-2026-12-25/compare.py
"""

import json
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
BEFORE = HERE.parent / "scenario-suite-2026-12-25e"
AFTER = HERE.parent / "scenario-suite-2026-12-25g"
sys.path.insert(0, str(ROOT / "scripts"))
from scenario_suite import (  # noqa: E402  (the suite's own)
    corrections_plot,
    paired_md_end,
    paired_md_start,
    paired_plot,
    paired_suite_row,
    paired_summary,
    suite_rows,
)


def main() -> int:
    before, after = suite_rows(BEFORE), suite_rows(AFTER)
    rows, diffs, nomask_diffs = [], [], []
    for k in sorted(before):
        row, d = paired_suite_row(k, BEFORE, AFTER, before[k], after[k])
        diffs += d
        if not k[2]:
            nomask_diffs += d
        rows.append(row)
    changed = [r for r in rows if r["piles_up"] or r["piles_down"]]
    nomask = [r for r in rows if not r["mask"]]
    summary = paired_summary(rows, diffs) | {
        "rows_changed": len(changed),
        "without_mask": paired_summary(nomask, nomask_diffs),
    }
    (HERE / "compare.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    s, n = summary, summary["without_mask"]
    md = [
        "# V1 without masks, the split of merged top-face regions fixed, against 7fa567e: the whole suite, "
        "20 piles per row",
        "",
        "Command: `python bench/results/no-mask-split-2026-12-25/compare.py` (inputs: "
        "`bench/results/scenario-suite-2026-12-25{e,g}/`; the rows with the mask are the same runs in both).",
        "",
        f"Slots filled, paired piles: {s['paired_piles']}; {s['piles_up']} up, {s['piles_down']} down "
        f"(in {s['rows_changed']} rows); mean change {s['mean_change_points']:+.2f} points over all piles, 95 % "
        f"interval [{s['mean_change_ci95_points'][0]:+.2f}, {s['mean_change_ci95_points'][1]:+.2f}]; over the "
        f"{n['paired_piles']} piles without the mask {n['mean_change_points']:+.2f} points "
        f"[{n['mean_change_ci95_points'][0]:+.2f}, {n['mean_change_ci95_points'][1]:+.2f}]. Rows meeting "
        f"the targets: {s['rows_met_before']} before, {s['rows_met_after']} after "
        f"(without the mask {n['rows_met_before']} -> {n['rows_met_after']} of {len(nomask)}).",
        "",
        "| scenario | noise | mask | slots before | slots after | piles up / down | "
        "corrections/bin before -> after | target before -> after |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            paired_md_start(r)
            + f"{r['after']:.3f} ± {r['after_ci95']:.3f} | {r['piles_up']} / {r['piles_down']} | "
            + paired_md_end(r)
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    paired_plot(
        rows,
        HERE / "compare.png",
        "slots filled, the region split fixed",
        "the whole suite (blue low, red high noise; o mask, s no mask)",
        label=True,
        xlabel="slots filled, before (7fa567e)",
    )
    corrections_plot(
        rows,
        HERE / "corrections.png",
        "corrections per bin, before (7fa567e)",
        "corrections per bin, the region split fixed",
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
