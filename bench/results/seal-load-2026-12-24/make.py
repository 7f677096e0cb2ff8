"""The seal rule's effect (issue 15 (c)): V1 at high and low noise, V2 and
V5 at low noise, 20 piles each (seed 0), with `[tool] seal_load` "total"
(the default) and "tension_and_shear". Runs `tightpack eval` per setting
and writes results.json, RESULTS.md and seal-load.png here, with the 95 %
intervals over the piles that `tightpack eval` reports.

    python bench/results/seal-load-2026-12-24/make.py [--episodes 20] [--threads 2]
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
RUNS = [("v1", "high"), ("v1", "low"), ("v2", "low"), ("v5", "low")]
RULES = ["total", "tension_and_shear"]


def cell_with(rule: str, tmp: pathlib.Path) -> pathlib.Path:
    text = (ROOT / "config" / "cell.toml").read_text()
    assert 'seal_load = "total"' in text
    p = tmp / f"cell-{rule}.toml"
    p.write_text(text.replace('seal_load = "total"', f'seal_load = "{rule}"'))
    return p


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as t:
        tmp = pathlib.Path(t)
        for pol, noise in RUNS:
            for rule in RULES:
                out = tmp / f"{pol}-{noise}-{rule}.json"
                exe = str(pathlib.Path(sys.executable).parent / "tightpack")
                cmd = [exe, "eval", "--policy", pol, "--noise", noise,
                       "--episodes", str(a.episodes), "--seed", "0", "--threads", str(a.threads),
                       "--cell", str(cell_with(rule, tmp)), "--quiet", "--json", str(out)]
                print(" ".join(cmd[1:]), file=sys.stderr, flush=True)
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
                d = json.loads(out.read_text())
                iv = d["intervals"]
                rows.append({
                    "policy": pol, "noise": noise, "seal_load": rule, "piles": d["episodes"],
                    "slots_filled": d["slots_filled_rate"], "slots_filled_ci95": iv["slots_filled_rate"],
                    "all_slots_filled": d["all_slots_filled_rate"], "all_slots_filled_ci95": iv["all_slots_filled_rate"],
                    "drops_per_bin": d["drops_per_bin"], "drops_per_bin_ci95": iv["drops_per_bin"],
                    "knocked_off_in_goal": d["failures"].get("knocked_off_in_goal", 0),
                    "failures": {k: v for k, v in d["failures"].items() if v},
                })
    cmd = "python bench/results/seal-load-2026-12-24/make.py " + f"--episodes {a.episodes} --threads {a.threads}"
    (HERE / "results.json").write_text(json.dumps({"command": cmd, "seed": 0, "rows": rows}, indent=1) + "\n")
    md = [f"<!-- {cmd} -->", "", f"# The seal rule (`[tool] seal_load`), {a.episodes} piles per row, seed 0", "",
          "| policy | noise | seal_load | slots filled (95 % CI) | all slots filled (95 % CI) | objects dropped per bin (95 % CI) | knocked_off_in_goal (all bins) |",
          "|---|---|---|---|---|---|---|"]

    def f(r: dict, k: str) -> str:
        return f"{r[k]:.3f} ({r[k + '_ci95'][0]:.3f}-{r[k + '_ci95'][1]:.3f})"

    for r in rows:
        md.append(f"| {r['policy'].upper()} | {r['noise']} | {r['seal_load']} | {f(r, 'slots_filled')} "
                  f"| {f(r, 'all_slots_filled')} | {f(r, 'drops_per_bin')} | {r['knocked_off_in_goal']} |")
    (HERE / "RESULTS.md").write_text("\n".join(md) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"{p.upper()} {n}" for p, n in RUNS]
    x = np.arange(len(RUNS))
    for ax, key, title in [(axes[0], "slots_filled", "slots filled"),
                           (axes[1], "drops_per_bin", "objects dropped per bin")]:
        for j, rule in enumerate(RULES):
            rs = [next(r for r in rows if r["policy"] == p and r["noise"] == n and r["seal_load"] == rule) for p, n in RUNS]
            v = np.array([r[key] for r in rs])
            lo = v - np.array([r[key + "_ci95"][0] for r in rs])
            hi = np.array([r[key + "_ci95"][1] for r in rs]) - v
            ax.bar(x + (j - 0.5) * 0.38, v, 0.38, yerr=[lo, hi], capsize=3, label=rule)
        ax.set_xticks(x, labels)
        ax.set_title(title + f" (95 % CI over {a.episodes} piles)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(HERE / "seal-load.png", dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
