"""V1 with a pull's turn going past the cup's twist lag and back (145e96b,
``CorrectionParams::pull_yaw_overshoot_fraction`` 1) against main before it
(19674aa), on the whole scenario suite: 40 rows of 20 piles (seeds
3000-3019), paired per pile. Slots filled and corrections per bin.

``cut-rule/`` holds the 20 rows without the mask run with a rule tried on top
and reverted (no overshoot for a face cut from a larger region), as
``examples/eval --json`` output with the per-episode ``drags`` and
``placements`` removed.

Reads ../scenario-suite-2026-12-25 (before), ../scenario-suite-2026-12-25b
(after) and cut-rule/; writes compare.json, COMPARE.md, compare.png and
corrections.png here.

    python bench/results/yaw-overshoot-2026-12-25/compare.py
"""

import json
import pathlib
import sys

from tightpack.evaluation import interval95

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
BEFORE = HERE.parent / "scenario-suite-2026-12-25"
AFTER = HERE.parent / "scenario-suite-2026-12-25b"
sys.path.insert(0, str(ROOT / "scripts"))
from scenario_suite import (  # noqa: E402  (the suite's own)
    corrections_plot,
    paired_fields,
    paired_md_start,
    paired_plot,
    per_pile,
    run_name,
    suite_key,
)


def mean(xs):
    return sum(xs) / len(xs)


def main() -> int:
    before = {suite_key(r): r for r in json.loads((BEFORE / "suite.json").read_text())["rows"]}
    after = {suite_key(r): r for r in json.loads((AFTER / "suite.json").read_text())["rows"]}
    rows, diffs, cut_diffs = [], [], []
    for k in sorted(before):
        f = f"{run_name(k)}.json"
        pb, pa = per_pile(BEFORE / "runs" / f), per_pile(AFTER / "runs" / f)
        d = [pa[s] - pb[s] for s in sorted(pa)]
        diffs += d
        cut_path = HERE / "cut-rule" / f
        cut = None
        if cut_path.exists():
            pc = per_pile(cut_path)
            cut = mean(list(pc.values()))
            cut_diffs += [pc[s] - pa[s] for s in sorted(pc)]
        b, a = before[k], after[k]
        rows.append(
            paired_fields(k, b, d)
            | {
                "after": a["slots_filled_rate"],
                "after_ci95": a["slots_ci95"],
                "cut_rule": cut,
                "corrections_before": b["corrections_per_bin"],
                "corrections_after": a["corrections_per_bin"],
                "target_before": bool(b["target_met"]),
                "target_after": bool(a["target_met"]),
            }
        )
    lo, hi = interval95(diffs)
    clo, chi = interval95(cut_diffs)
    ratios = sorted(r["corrections_after"] / r["corrections_before"] for r in rows)
    summary = {
        "paired_piles": len(diffs),
        "piles_up": sum(r["piles_up"] for r in rows),
        "piles_down": sum(r["piles_down"] for r in rows),
        "mean_change_points": 100 * (lo + hi) / 2,
        "mean_change_ci95_points": [100 * lo, 100 * hi],
        "rows_met_before": sum(r["target_before"] for r in rows),
        "rows_met_after": sum(r["target_after"] for r in rows),
        "rows_fewer_corrections": sum(r["corrections_after"] < r["corrections_before"] for r in rows),
        "corrections_ratio_median": (ratios[19] + ratios[20]) / 2,
        "cut_rule_paired_piles": len(cut_diffs),
        "cut_rule_change_points": 100 * (clo + chi) / 2,
        "cut_rule_change_ci95_points": [100 * clo, 100 * chi],
    }
    (HERE / "compare.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    s = summary
    md = [
        "# V1 with the turn past the cup's twist lag (145e96b) against 19674aa: the whole suite, 20 piles per row",
        "",
        "Command: `python bench/results/yaw-overshoot-2026-12-25/compare.py` (inputs: "
        "`bench/results/scenario-suite-2026-12-25{,b}/` and `cut-rule/`).",
        "",
        f"Slots filled, paired piles: {s['paired_piles']}; {s['piles_up']} up, {s['piles_down']} down; mean change "
        f"{s['mean_change_points']:+.2f} points, 95 % interval [{100 * lo:+.2f}, {100 * hi:+.2f}]. "
        f"Rows meeting the targets: {s['rows_met_before']} before, {s['rows_met_after']} after. "
        f"Corrections per bin fell in {s['rows_fewer_corrections']} of 40 rows (median ratio "
        f"{s['corrections_ratio_median']:.2f}).",
        "",
        f"The cut rule (rows without the mask, against the after column): {s['cut_rule_paired_piles']} paired piles, "
        f"{s['cut_rule_change_points']:+.2f} points, 95 % interval [{100 * clo:+.2f}, {100 * chi:+.2f}]; reverted.",
        "",
        "| scenario | noise | mask | slots before | slots after | cut rule | piles up / down | corrections/bin before -> after | target before -> after |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    verdict = {True: "met", False: "not met"}
    for r in rows:
        c = "" if r["cut_rule"] is None else f"{r['cut_rule']:.3f}"
        md.append(
            paired_md_start(r)
            + f"{r['after']:.3f} ± {r['after_ci95']:.3f} | {c} | {r['piles_up']} / {r['piles_down']} | "
            f"{r['corrections_before']:.1f} -> {r['corrections_after']:.1f} | "
            f"{verdict[r['target_before']]} -> {verdict[r['target_after']]} |"
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    paired_plot(
        rows,
        HERE / "compare.png",
        "slots filled with the turn past the lag (145e96b)",
        "the whole suite (blue low, red high noise; o mask, s no mask)",
        label=True,
        xlabel="slots filled before (19674aa)",
    )
    corrections_plot(
        rows,
        HERE / "corrections.png",
        "corrections per bin before (19674aa)",
        "corrections per bin with the turn past the lag (145e96b)",
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
