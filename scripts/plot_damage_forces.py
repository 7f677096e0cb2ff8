"""Plot the contact-force calibration of ``tool.damage_force_n``.

Usage: ``python scripts/plot_damage_forces.py bench/results/damage-forces-2026-12-17.json``
(the JSON of the ``damage_forces`` example). Writes the PNG beside it: per
noise level, the exceedance curve (contact runs per episode whose peak
exceeds a force) for each contact class, with the chosen threshold.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

THRESHOLD_N = 150.0


def main(path: str) -> Path:
    doc = json.loads(Path(path).read_text())
    peaks = doc["peaks"]
    noises = [s["noise"] for s in doc["summary"]]
    episodes = {s["noise"]: s["episodes"] for s in doc["summary"]}
    fig, axes = plt.subplots(1, len(noises), figsize=(5 * len(noises), 4), sharey=True)
    axes = np.atleast_1d(axes)
    forces = np.logspace(np.log10(doc["floor_n"]), 3, 60)
    for ax, n in zip(axes, noises):
        mine = [p for p in peaks if p["noise"] == n]
        groups: dict[str, list[float]] = {}
        for p in mine:
            label = "nudge (any contact)" if p["outcome"] == "progress:nudged" else p["class"].replace("_", "-")
            groups.setdefault(label, []).append(p["peak_n"])
        for label, v in sorted(groups.items()):
            arr = np.asarray(v)
            ax.step(forces, [(arr > f).sum() / episodes[n] for f in forces], where="post", label=label)
        ax.axvline(THRESHOLD_N, color="k", ls="--", lw=1, label=f"damage_force_n = {THRESHOLD_N:.0f} N")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=0.1)
        ax.set_xlabel("peak contact force (N)")
        ax.set_title(f"V1, noise {n} ({episodes[n]} episodes)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("contact runs per episode above the force")
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.suptitle("Contact forces of the scripted V1 pipeline on the default task")
    fig.tight_layout()
    out = Path(path).with_suffix(".png")
    fig.savefig(out, dpi=110)
    return out


if __name__ == "__main__":
    print(main(sys.argv[1] if len(sys.argv) > 1 else "bench/results/damage-forces-2026-12-17.json"))
