"""The re-pick from the goal bin (issue 15; `CorrectionParams::repick_rise_fraction`,
not in the paper): V1 on the default task (9 soap bars, the default cell) at
low and high noise, with the renderer's mask and without it, with the
re-pick (the default, 0.4) and without it (0: the paper's Alg. 4). Writes
results.json, RESULTS.md and repick.png here, with the 95 % intervals over
the piles (`tightpack.evaluation.interval95`, as `tightpack eval`).

    python bench/results/repick-2026-12-24/make.py [--episodes 60] [--seed 100] [--threads 2]

``--replot`` redraws RESULTS.md and repick.png from results.json.
"""

import argparse
import json
import pathlib
import sys

import numpy as np
from tqdm import tqdm

from tightpack import _core
from tightpack.evaluation import interval95

HERE = pathlib.Path(__file__).resolve().parent
ROWS = [("low", True), ("high", True), ("low", False), ("high", False)]
SETTINGS = [("re-pick off (Alg. 4)", 0.0), ("re-pick on (default)", 0.4)]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--replot", action="store_true", help="redraw from results.json")
    a = ap.parse_args()
    if a.replot:
        saved = json.loads((HERE / "results.json").read_text())
        return write(saved["rows"], saved["command"], a)
    rows = []
    jobs = [(n, m, s) for n, m in ROWS for s in SETTINGS]
    for noise, mask, (label, frac) in tqdm(jobs, desc="re-pick study", unit="run", file=sys.stderr):
        text, _ = _core.evaluate_scripted(
            "v1", noise, a.episodes, a.seed, a.threads, None, None, None, mask,
            json.dumps({"repick_rise_fraction": frac}),
        )
        d = json.loads(text)
        eps = [e["metrics"] for e in d["per_episode"]]
        filled = [m["slots_filled"] / m["num_slots"] for m in eps]
        whole = [float(bool(m["success"])) for m in eps]
        iv = {"slots_filled_rate": interval95(filled), "all_slots_filled_rate": interval95(whole)}
        rows.append({
            "noise": noise, "mask": mask, "setting": label, "repick_rise_fraction": frac,
            "piles": d["episodes"],
            "slots_filled": d["slots_filled_rate"], "slots_filled_ci95": iv["slots_filled_rate"],
            "all_slots_filled": d["all_slots_filled_rate"], "all_slots_filled_ci95": iv["all_slots_filled_rate"],
            "robot_time_s_per_bin": d["robot_time_s_per_bin"],
            "misplaced_in_goal": d["failures"].get("misplaced_in_goal", 0),
            "knocked_off_in_goal": d["failures"].get("knocked_off_in_goal", 0),
            "failures": {k: v for k, v in d["failures"].items() if v},
        })
    cmd = (f"python bench/results/repick-2026-12-24/make.py --episodes {a.episodes} "
           f"--seed {a.seed} --threads {a.threads}")
    (HERE / "results.json").write_text(json.dumps({"command": cmd, "rows": rows}, indent=1) + "\n")
    return write(rows, cmd, a)


def write(rows: list, cmd: str, a: argparse.Namespace) -> int:
    """RESULTS.md and repick.png from the rows."""
    a.episodes = rows[0]["piles"]
    md = [f"<!-- {cmd} -->", "",
          f"# The re-pick from the goal bin: V1, default task, {a.episodes} piles per row (seeds {a.seed}-{a.seed + a.episodes - 1})", "",
          "| noise | mask | setting | slots filled (95 % CI) | all slots filled (95 % CI) | re-picks (all bins) | knocked_off_in_goal (all bins) | robot s per bin |",
          "|---|---|---|---|---|---|---|---|"]

    def f(r: dict, k: str) -> str:
        return f"{r[k]:.3f} ({r[k + '_ci95'][0]:.3f}-{r[k + '_ci95'][1]:.3f})"

    for r in rows:
        md.append(f"| {r['noise']} | {'yes' if r['mask'] else 'no'} | {r['setting']} | {f(r, 'slots_filled')} "
                  f"| {f(r, 'all_slots_filled')} | {r['misplaced_in_goal']} | {r['knocked_off_in_goal']} "
                  f"| {r['robot_time_s_per_bin']:.0f} |")
    (HERE / "RESULTS.md").write_text("\n".join(md) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"{n}, {'mask' if m else 'no mask'}" for n, m in ROWS]
    x = np.arange(len(ROWS))
    for ax, key, title, lo_y in [(axes[0], "slots_filled", "slots filled", 0.5),
                                 (axes[1], "all_slots_filled", "bins with every slot filled", 0.0)]:
        for j, (label, _) in enumerate(SETTINGS):
            rs = [next(r for r in rows if r["noise"] == n and r["mask"] == m and r["setting"] == label) for n, m in ROWS]
            v = np.array([r[key] for r in rs])
            lo = np.clip(v - np.array([r[key + "_ci95"][0] for r in rs]), 0, None)
            hi = np.clip(np.array([r[key + "_ci95"][1] for r in rs]) - v, 0, None)
            ax.bar(x + (j - 0.5) * 0.38, v, 0.38, yerr=[lo, hi], capsize=3, label=label)
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_ylim(lo_y, 1.05)
        ax.set_title(title + f" (95 % CI over {a.episodes} piles)")
    axes[0].legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(HERE / "repick.png", dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
