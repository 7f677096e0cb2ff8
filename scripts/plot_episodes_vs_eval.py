"""Plot the primitive-level ids' scripted episodes against the pipelines.

Usage: ``python scripts/plot_episodes_vs_eval.py bench/results/episodes-vs-eval-2026-12-17.json``
(the JSON of the ``episodes_vs_eval`` example). Writes the PNG beside it:
per metric and noise level, the mean over the piles of each run with its
95 % interval (1.96 standard errors).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

METRICS = [
    ("slots_filled_rate", "slots filled"),
    ("volumetric_error_pct", "volumetric error (%)"),
    ("recall_5mm", "pose recall @ 5 mm"),
]


def main(path: str) -> Path:
    doc = json.loads(Path(path).read_text())
    runs = list(dict.fromkeys(s["run"] for s in doc["summary"]))
    noises = list(dict.fromkeys(s["noise"] for s in doc["summary"]))
    by = {(s["run"], s["noise"]): s["metrics"] for s in doc["summary"]}
    fig, axes = plt.subplots(1, len(METRICS), figsize=(5 * len(METRICS), 4))
    width = 0.8 / len(runs)
    x = np.arange(len(noises))
    for ax, (key, label) in zip(axes, METRICS):
        for j, run in enumerate(runs):
            m = [by[(run, n)][key]["mean"] for n in noises]
            h = [by[(run, n)][key]["ci95"] for n in noises]
            ax.bar(x + (j - (len(runs) - 1) / 2) * width, m, width, yerr=h, capsize=3, label=run)
        ax.set_xticks(x, [f"noise {n}" for n in noises])
        ax.set_title(label)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Scripted episodes of each id vs the pipelines, {doc['episodes']} piles per noise level (95 % intervals)")
    fig.tight_layout()
    out = Path(path).with_suffix(".png")
    fig.savefig(out, dpi=110)
    return out


if __name__ == "__main__":
    print(main(sys.argv[1] if len(sys.argv) > 1 else "bench/results/episodes-vs-eval-2026-12-17.json"))
