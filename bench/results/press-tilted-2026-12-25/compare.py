"""V1 with a part too tilted to re-pick pressed flat at its raised end
(``CorrectionParams::max_presses`` 4, ``primitives::press_flat``, only a
part whose face fits its slot: ``Misplaced::face_fits_slot``; d9b510a)
against main before it (a6c4a31), on the whole scenario suite: 40 rows of 20
piles (seeds 3000-3019), paired per pile. Slots filled and corrections per
bin. The ``first press`` column is the press without the face check
(f73f249, ../scenario-suite-2026-12-25c).

``wall-yield/`` holds two rows run with TIGHTPUSHPLACE's compliant-wall
lean (``PushParams::wall_yield_m``, 6 mm) cut to 3 mm and to 0, tried first
and reverted, as ``examples/eval --json`` output with the per-episode
``drags`` and ``placements`` removed.

Reads ../scenario-suite-2026-12-25b (before), ../scenario-suite-2026-12-25d
(after), ../scenario-suite-2026-12-25c (first press) and wall-yield/; writes compare.json, COMPARE.md, compare.png and
corrections.png here.

    python bench/results/press-tilted-2026-12-25/compare.py
"""

import json
import pathlib
import sys

from tightpack.evaluation import interval95

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
BEFORE = HERE.parent / "scenario-suite-2026-12-25b"
AFTER = HERE.parent / "scenario-suite-2026-12-25d"
FIRST = HERE.parent / "scenario-suite-2026-12-25c"
sys.path.insert(0, str(ROOT / "scripts"))
from scenario_suite import (  # noqa: E402  (the suite's own)
    corrections_plot,
    paired_md_end,
    paired_md_start,
    paired_plot,
    paired_suite_row,
    paired_summary,
    per_pile,
    run_name,
    suite_rows,
)

YIELDS = (("3 mm", "y3mm"), ("0", "y0"))


def mean(xs):
    return sum(xs) / len(xs)


def main() -> int:
    before, after, first = suite_rows(BEFORE), suite_rows(AFTER), suite_rows(FIRST)
    rows, diffs, first_diffs = [], [], []
    yield_diffs = {tag: [] for _, tag in YIELDS}
    yield_rows = []
    for k in sorted(before):
        f = f"{run_name(k)}.json"
        row, d = paired_suite_row(k, BEFORE, AFTER, before[k], after[k])
        diffs += d
        pb, pf = per_pile(BEFORE / "runs" / f), per_pile(FIRST / "runs" / f)
        first_diffs += [pf[s] - pb[s] for s in sorted(pf)]
        rows.append(
            row
            | {
                "first_press": first[k]["slots_filled_rate"],
                "presses_after": json.loads((AFTER / "runs" / f).read_text())["failures"].get("pressed_tilted", 0),
            }
        )
        ys = {}
        for _, tag in YIELDS:
            p = HERE / "wall-yield" / tag / f
            if p.exists():
                py = per_pile(p)
                yield_diffs[tag] += [py[s] - pb[s] for s in sorted(py)]
                ys[tag] = mean(list(py.values()))
        if ys:
            yield_rows.append({"scenario": k[0], "noise": k[1], "mask": k[2], "before": before[k]["slots_filled_rate"]} | ys)
    flo, fhi = interval95(first_diffs)
    ratios = sorted(r["corrections_after"] / r["corrections_before"] for r in rows)
    summary = paired_summary(rows, diffs) | {
        "rows_fewer_corrections": sum(r["corrections_after"] < r["corrections_before"] for r in rows),
        "corrections_ratio_median": (ratios[19] + ratios[20]) / 2,
        "first_press_change_points": 100 * (flo + fhi) / 2,
        "first_press_change_ci95_points": [100 * flo, 100 * fhi],
        "rows_met_first_press": sum(bool(r["target_met"]) for r in first.values()),
        "wall_yield": {},
    }
    for name, tag in YIELDS:
        ylo, yhi = interval95(yield_diffs[tag])
        summary["wall_yield"][name] = {
            "paired_piles": len(yield_diffs[tag]),
            "change_points": 100 * (ylo + yhi) / 2,
            "change_ci95_points": [100 * ylo, 100 * yhi],
        }
    (HERE / "compare.json").write_text(
        json.dumps({"summary": summary, "rows": rows, "wall_yield_rows": yield_rows}, indent=1) + "\n"
    )
    s = summary
    md = [
        "# V1 with a part too tilted to re-pick pressed flat (d9b510a) against a6c4a31: the whole suite, "
        "20 piles per row",
        "",
        "Command: `python bench/results/press-tilted-2026-12-25/compare.py` (inputs: "
        "`bench/results/scenario-suite-2026-12-25{b,c,d}/` and `wall-yield/`).",
        "",
        f"Slots filled, paired piles: {s['paired_piles']}; {s['piles_up']} up, {s['piles_down']} down; mean change "
        f"{s['mean_change_points']:+.2f} points, 95 % interval "
        f"[{s['mean_change_ci95_points'][0]:+.2f}, {s['mean_change_ci95_points'][1]:+.2f}]. "
        f"Rows meeting the targets: {s['rows_met_before']} before, {s['rows_met_after']} after. "
        f"Corrections per bin fell in {s['rows_fewer_corrections']} of 40 rows (median ratio "
        f"{s['corrections_ratio_median']:.2f}).",
        "",
        f"The first press, without the face check (f73f249, `-25c`): {s['first_press_change_points']:+.2f} points, "
        f"95 % interval [{100 * flo:+.2f}, {100 * fhi:+.2f}], {s['rows_met_first_press']} rows met.",
        "",
        "| scenario | noise | mask | slots before | slots after | first press | piles up / down | presses (20 bins) | "
        "corrections/bin before -> after | target before -> after |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            paired_md_start(r)
            + f"{r['after']:.3f} ± {r['after_ci95']:.3f} | {r['first_press']:.3f} | {r['piles_up']} / {r['piles_down']} | "
            f"{r['presses_after']} | "
            + paired_md_end(r)
        )
    md += [
        "",
        "## Tried first and reverted: a smaller compliant-wall lean (`PushParams::wall_yield_m`, default 6 mm)",
        "",
        "Without the press, against the before column (no press either):",
        "",
        "| scenario | noise | mask | slots before | lean 3 mm | lean 0 |",
        "|---|---|---|---|---|---|",
    ]
    for r in yield_rows:
        mask = "yes" if r["mask"] else "no"
        md.append(
            f"| {r['scenario']} | {r['noise']} | {mask} | {r['before']:.3f} | {r.get('y3mm', float('nan')):.3f} | "
            f"{r.get('y0', float('nan')):.3f} |"
        )
    for name, _ in YIELDS:
        w = s["wall_yield"][name]
        md.append("")
        md.append(
            f"Lean {name}: {w['paired_piles']} paired piles, {w['change_points']:+.2f} points, 95 % interval "
            f"[{w['change_ci95_points'][0]:+.2f}, {w['change_ci95_points'][1]:+.2f}]."
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    paired_plot(
        rows,
        HERE / "compare.png",
        "slots filled with the press (max_presses 4)",
        "the whole suite (blue low, red high noise; o mask, s no mask)",
        label=True,
        xlabel="slots filled before (a6c4a31)",
    )
    corrections_plot(
        rows,
        HERE / "corrections.png",
        "corrections per bin before (a6c4a31)",
        "corrections per bin with the press",
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
