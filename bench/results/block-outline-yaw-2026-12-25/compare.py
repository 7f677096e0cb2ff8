"""A rule tried and reverted (session 24): without the mask, the parts of a
rectangular block of touching tops take the block's outline direction as
their yaw (``block-outline.patch``, on 42283c7). V1 on 16 of the suite's 20
rows without the mask, 20 piles each (seeds 3000-3019), run with
``examples/eval --no-mask`` (``runs/``, per-episode ``drags`` and
``placements`` removed), paired per pile against the suite run at 145e96b
(../scenario-suite-2026-12-25b/). The last 4 rows (soap-two-layers,
tea-flat) were not run: the rule was reverted on the first 16.

Writes compare.json and COMPARE.md here.

    python bench/results/block-outline-yaw-2026-12-25/compare.py
"""

import json
import pathlib
import sys

from tightpack.evaluation import interval95

HERE = pathlib.Path(__file__).resolve().parent
BEFORE = HERE.parent / "scenario-suite-2026-12-25b"
sys.path.insert(0, str(HERE.parents[2] / "scripts"))
from scenario_suite import paired_fields, per_pile, run_name, suite_key  # noqa: E402  (the suite's own)


def main() -> int:
    before = {suite_key(r): r for r in json.loads((BEFORE / "suite.json").read_text())["rows"]}
    rows, diffs = [], []
    for k in sorted(before):
        path = HERE / "runs" / f"{run_name(k)}.json"
        if not path.exists():
            continue
        pb, pa = per_pile(BEFORE / "runs" / path.name), per_pile(path)
        d = [pa[s] - pb[s] for s in sorted(pa)]
        diffs += d
        rows.append(paired_fields(k, before[k], d) | {"after": sum(pa.values()) / len(pa)})
    lo, hi = interval95(diffs)
    summary = {
        "paired_piles": len(diffs),
        "mean_change_points": 100 * (lo + hi) / 2,
        "mean_change_ci95_points": [100 * lo, 100 * hi],
    }
    (HERE / "compare.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    md = [
        "# The block-outline yaw (reverted) against 145e96b: 16 suite rows without the mask, 20 piles each",
        "",
        "Command: `python bench/results/block-outline-yaw-2026-12-25/compare.py`.",
        "",
        f"Paired piles: {len(diffs)}; mean change {summary['mean_change_points']:+.2f} points, "
        f"95 % interval [{100 * lo:+.2f}, {100 * hi:+.2f}].",
        "",
        "| scenario | noise | slots at 145e96b | with the block-outline yaw | piles up / down |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['scenario']} | {r['noise']} | {r['before']:.3f} ± {r['before_ci95']:.3f} | {r['after']:.3f} | "
            f"{r['piles_up']} / {r['piles_down']} |"
        )
    (HERE / "COMPARE.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
