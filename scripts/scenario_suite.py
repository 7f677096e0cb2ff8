"""V1 on the scenario suite (``config/scenarios/*.toml``) at low and high
noise, with the renderer's mask and without it (``--no-mask``: geometric
segmentation, what the real cell uses), against issue 15's targets.

Usage::

    python scripts/scenario_suite.py --out bench/results/scenario-suite-2026-12-23 [--episodes 20] [--seed 3000] [--quick]
    python scripts/scenario_suite.py --out DIR --masks no --reuse OLD/suite.json   # rerun the rows without the mask

Per scenario, noise level and mask setting: ``tightpack eval --policy v1
--scenario FILE --episodes N --seed S --noise L [--no-mask] --json``, then
the slots filled (mean, 95 % interval over piles: 1.96 standard errors),
the volumetric error, the transfer success and the failure reasons.
Targets: slots filled >= 0.98 at low and >= 0.95 at high noise, and the
``--no-mask`` run within 3 points of the masked one. ``--quick``: 2 piles
per cell of the table.

A scenario that needs another cell than the default names it in a comment
line ``# cell: PATH`` (relative to the repository root), e.g. the mixed pile
sorted into two boxes needs ``config/cell-two-goal-bins.toml``; its rows
run with ``--cell PATH``.

Writes ``suite.json``, ``README.md`` (the table with verdicts) and
``suite.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "config" / "scenarios"
TARGET = {"low": 0.98, "high": 0.95}
MASK_GAP = 0.03


def tightpack() -> list[str]:
    exe = Path(sys.executable).with_name("tightpack")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "tightpack.cli"]


def mean_ci(xs: list[float]) -> tuple[float, float]:
    if not xs:
        return math.nan, math.nan
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, math.nan
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    return m, 1.96 * sd / math.sqrt(len(xs))


def cell_of(scn: Path) -> Path | None:
    """The cell a scenario file names in a ``# cell: PATH`` line, if any."""
    for line in scn.read_text().splitlines():
        t = line.strip()
        if t.startswith("# cell:"):
            return ROOT / t[len("# cell:") :].strip()
    return None


def run_cell(scn: Path, noise: str, mask: bool, episodes: int, seed: int, out: Path, threads: int = 0) -> dict[str, Any]:
    name = f"{scn.stem}-{noise}-{'mask' if mask else 'nomask'}"
    js = out / "runs" / f"{name}.json"
    cmd = tightpack() + [
        "eval",
        "--policy",
        "v1",
        "--scenario",
        str(scn),
        "--episodes",
        str(episodes),
        "--seed",
        str(seed),
        "--noise",
        noise,
        "--json",
        str(js),
        "--per-episode",
        "--threads",
        str(threads),
        "--quiet",
    ]
    if not mask:
        cmd.append("--no-mask")
    cell = cell_of(scn)
    if cell is not None:
        cmd += ["--cell", str(cell)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    row: dict[str, Any] = {
        "scenario": scn.stem,
        "cell": str(cell.relative_to(ROOT)) if cell is not None else "config/cell.toml",
        "noise": noise,
        "mask": mask,
        "episodes": episodes,
        "seed": seed,
        "rc": p.returncode,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if p.returncode != 0 or not js.exists():
        lines = [x for x in (p.stderr or p.stdout).splitlines() if x.strip()]
        row["error"] = lines[-1] if lines else f"exit status {p.returncode}"
        return row
    rep = json.loads(js.read_text())
    eps = rep["per_episode"]
    slots = [e["slots_filled_rate"] for e in eps]
    vol = [e["volumetric_error_pct"] for e in eps]
    m, h = mean_ci(slots)
    vm, vh = mean_ci(vol)
    fails = Counter({k: int(v) for k, v in (rep.get("failures") or {}).items()})
    row.update(
        slots_filled_rate=m,
        slots_ci95=h,
        volumetric_error_pct=vm,
        volumetric_ci95=vh,
        transfer_success_rate=rep["transfer_success_rate"],
        corrections_per_bin=rep["corrections_per_bin"],
        all_slots_filled=sum(1 for e in eps if e["slots_filled_rate"] >= 1.0),
        terminal=dict(Counter(str(e["terminal_failure"]) for e in eps if e.get("terminal_failure"))),
        failures=dict(fails.most_common(4)),
        wall_s_per_bin=rep["wall_time_s_per_bin"],
    )
    return row


def verdicts(rows: list[dict[str, Any]]) -> None:
    by = {(r["scenario"], r["noise"], r["mask"]): r for r in rows}
    for r in rows:
        if "slots_filled_rate" not in r:
            r["target_met"] = False
            continue
        ok = r["slots_filled_rate"] >= TARGET[r["noise"]]
        if not r["mask"]:
            m = by.get((r["scenario"], r["noise"], True), {})
            gap = m.get("slots_filled_rate", math.nan) - r["slots_filled_rate"]
            r["gap_to_mask"] = gap
            ok = ok and gap <= MASK_GAP
        r["target_met"] = ok


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    out = [
        "# V1 on the scenario suite",
        "",
        f"Command: `{meta['command']}`  ",
        f"Commit {meta['commit']}, {meta['machine']}, {meta['date']}, {meta['wall_s']:.0f} s.  ",
        f"{meta['episodes']} piles per row (seeds {meta['seed']}..{meta['seed'] + meta['episodes'] - 1}), default cell "
        "unless the row names one. "
        "Slots filled and volumetric error: mean ± 95 % interval over piles. Target: slots >= 0.98 (low) / 0.95 (high), "
        "and without the mask within 3 points of the masked run.",
    ]
    if meta.get("reused_from"):
        ran = "with the mask" if meta["masks_run"] == "yes" else "without the mask"
        out.append(f"Only the rows {ran} ran here; the others are reused from `{meta['reused_from']}`.")
    out += [
        "",
        "| scenario | noise | mask | slots filled | all slots | vol. error % | corrections/bin | terminal | most frequent failures | target |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "slots_filled_rate" not in r:
            out.append(f"| {r['scenario']} | {r['noise']} | {'yes' if r['mask'] else 'no'} | {r.get('error', '')[:80]} | | | | | | no |")
            continue
        fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items()) or "-"
        term = ", ".join(f"{k} {v}" for k, v in r["terminal"].items()) or "-"
        gap = f" (gap {100 * r['gap_to_mask']:+.1f} pt)" if "gap_to_mask" in r else ""
        scn = r["scenario"] + (f" (`{r['cell']}`)" if r.get("cell", "config/cell.toml") != "config/cell.toml" else "")
        out.append(
            f"| {scn} | {r['noise']} | {'yes' if r['mask'] else 'no'} | "
            f"{r['slots_filled_rate']:.3f} ± {r['slots_ci95']:.3f} | {r['all_slots_filled']}/{r['episodes']} | "
            f"{r['volumetric_error_pct']:.2f} ± {r['volumetric_ci95']:.2f} | {r['corrections_per_bin']:.1f} | {term} | {fails} | "
            f"{'met' if r['target_met'] else 'not met'}{gap} |"
        )
    met = sum(r["target_met"] for r in rows)
    out += ["", f"Targets met in {met} of {len(rows)} rows."]
    return "\n".join(out) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scns = list(dict.fromkeys(r["scenario"] for r in rows))
    combos = [("low", True), ("low", False), ("high", True), ("high", False)]
    by = {(r["scenario"], r["noise"], r["mask"]): r for r in rows}
    fig, ax = plt.subplots(figsize=(max(8, 1.6 * len(scns)), 4.5))
    x = np.arange(len(scns))
    w = 0.2
    for j, (n, m) in enumerate(combos):
        ys = [by.get((s, n, m), {}).get("slots_filled_rate", np.nan) for s in scns]
        es = [by.get((s, n, m), {}).get("slots_ci95", 0.0) for s in scns]
        ax.bar(x + (j - 1.5) * w, ys, w, yerr=es, capsize=2, label=f"{n} noise, {'mask' if m else 'no mask'}")
    ax.axhline(0.98, color="k", ls="--", lw=1)
    ax.axhline(0.95, color="k", ls=":", lw=1)
    ax.set_xticks(x, scns, rotation=20, fontsize=8)
    ax.set_ylabel("slots filled (V1)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("V1 on the scenario suite (targets: 0.98 low, 0.95 high)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def suite_key(row: dict[str, Any]) -> tuple[str, str, bool]:
    """A suite row's (scenario, noise, mask)."""
    return (row["scenario"], row["noise"], bool(row["mask"]))


def run_name(key: tuple[str, str, bool]) -> str:
    """The stem of a row's run file in ``runs/``, e.g. ``cube-high-nomask``."""
    return f"{key[0]}-{key[1]}-{'mask' if key[2] else 'nomask'}"


def per_pile(path: Path) -> dict[int, float]:
    """Slots filled per pile, by seed, of a row's run: ``tightpack eval
    --json`` (a suite run) or ``examples/eval --json`` output."""
    out = {}
    for e in json.loads(Path(path).read_text())["per_episode"]:
        m = e.get("metrics")
        out[e["seed"]] = m["slots_filled"] / m["num_slots"] if m else e["slots_filled_rate"]
    return out


def paired_fields(key: tuple[str, str, bool], before: dict[str, Any], diffs: list[float]) -> dict[str, Any]:
    """The fields every row of a paired comparison of suite runs starts with:
    the row, the before run's slots filled and interval, and how many of its
    piles rose and fell (``diffs``: after minus before, per pile)."""
    return {
        "scenario": key[0],
        "noise": key[1],
        "mask": key[2],
        "before": before["slots_filled_rate"],
        "before_ci95": before["slots_ci95"],
        "piles_up": sum(x > 1e-9 for x in diffs),
        "piles_down": sum(x < -1e-9 for x in diffs),
    }


def paired_md_start(row: dict[str, Any]) -> str:
    """The first cells of a paired comparison's Markdown row (a row of
    :func:`paired_fields`): scenario, noise, mask and the before run's slots
    filled with its interval."""
    mask = "yes" if row["mask"] else "no"
    return f"| {row['scenario']} | {row['noise']} | {mask} | {row['before']:.3f} ± {row['before_ci95']:.3f} | "


def suite_rows(run_dir: Path) -> dict[tuple[str, str, bool], dict[str, Any]]:
    """A suite run's rows (``run_dir/suite.json``) by :func:`suite_key`."""
    return {suite_key(r): r for r in json.loads((Path(run_dir) / "suite.json").read_text())["rows"]}


def paired_suite_row(
    key: tuple[str, str, bool],
    before_dir: Path,
    after_dir: Path,
    before: dict[str, Any],
    after: dict[str, Any],
) -> tuple[dict[str, Any], list[float]]:
    """One row of a paired comparison of two suite runs, and its per-pile
    differences in slots filled (after minus before, by seed):
    :func:`paired_fields` plus the after run's slots filled and interval,
    corrections per bin before and after, and the targets' verdicts.
    ``before``/``after``: the row in each run's ``suite.json``."""
    f = f"{run_name(key)}.json"
    pb, pa = per_pile(Path(before_dir) / "runs" / f), per_pile(Path(after_dir) / "runs" / f)
    d = [pa[s] - pb[s] for s in sorted(pa)]
    row = paired_fields(key, before, d) | {
        "after": after["slots_filled_rate"],
        "after_ci95": after["slots_ci95"],
        "corrections_before": before["corrections_per_bin"],
        "corrections_after": after["corrections_per_bin"],
        "target_before": bool(before["target_met"]),
        "target_after": bool(after["target_met"]),
    }
    return row, d


def paired_summary(rows: list[dict[str, Any]], diffs: list[float]) -> dict[str, Any]:
    """The summary every paired comparison of suite runs starts with (rows
    of :func:`paired_suite_row`, all their per-pile differences): piles,
    how many rose and fell, the mean change in points with its 95 %
    interval (:func:`tightpack.evaluation.interval95`), rows meeting the
    targets before and after."""
    from tightpack.evaluation import interval95

    lo, hi = interval95(diffs)
    return {
        "paired_piles": len(diffs),
        "piles_up": sum(r["piles_up"] for r in rows),
        "piles_down": sum(r["piles_down"] for r in rows),
        "mean_change_points": 100 * (lo + hi) / 2,
        "mean_change_ci95_points": [100 * lo, 100 * hi],
        "rows_met_before": sum(r["target_before"] for r in rows),
        "rows_met_after": sum(r["target_after"] for r in rows),
    }


def paired_md_end(row: dict[str, Any]) -> str:
    """The last cells of a paired comparison's Markdown row (a row of
    :func:`paired_suite_row`): corrections per bin and the targets' verdicts,
    before -> after."""
    verdict = {True: "met", False: "not met"}
    return (
        f"{row['corrections_before']:.1f} -> {row['corrections_after']:.1f} | "
        f"{verdict[row['target_before']]} -> {verdict[row['target_after']]} |"
    )


def paired_plot(
    rows: list[dict[str, Any]],
    path: Path,
    ylabel: str,
    title: str,
    label: bool = False,
    xlabel: str = "slots filled before (-24g)",
) -> None:
    """Slots filled per suite row, before (x) against after (y), with their
    95 % intervals: blue low, red high noise; o with the mask, s without.
    Each row needs ``noise``, ``mask``, ``before``, ``before_ci95``,
    ``after``, ``after_ci95`` (and ``scenario`` for ``label``). For a
    comparison of two suite runs (``bench/results/*/compare.py``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 8))
    for r in rows:
        col = "tab:blue" if r["noise"] == "low" else "tab:red"
        mk = "o" if r["mask"] else "s"
        ax.errorbar(r["before"], r["after"], xerr=r["before_ci95"], yerr=r["after_ci95"], fmt=mk, color=col, alpha=0.7, ms=5)
        if label:
            ax.annotate(r["scenario"].split("-")[0], (r["before"], r["after"]), fontsize=7, alpha=0.7)
    lo = min(min(r["before"], r["after"]) for r in rows) - 0.05
    ax.plot([lo, 1.01], [lo, 1.01], "k--", lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def corrections_plot(rows: list[dict[str, Any]], path: Path, xlabel: str, ylabel: str) -> None:
    """Corrections per bin per suite row, before (x) against after (y): blue
    low, red high noise; o with the mask, s without. Each row needs
    ``noise``, ``mask``, ``corrections_before`` and ``corrections_after``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    for r in rows:
        col = "tab:blue" if r["noise"] == "low" else "tab:red"
        ax.plot(r["corrections_before"], r["corrections_after"], "o" if r["mask"] else "s", color=col, alpha=0.7)
    top = max(max(r["corrections_before"], r["corrections_after"]) for r in rows) * 1.05
    ax.plot([0, top], [0, top], "k--", lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title("fine-correction actions per bin, 40 suite rows (blue low, red high; o mask, s no mask)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3000)
    ap.add_argument("--quick", action="store_true", help="2 piles per row")
    ap.add_argument("--threads", type=int, default=0, help="eval worker threads (0 = all cores)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these scenarios (file stems)")
    ap.add_argument(
        "--masks",
        choices=("both", "yes", "no"),
        default="both",
        help="which mask settings run (default both); the other rows come from --reuse",
    )
    ap.add_argument(
        "--reuse",
        metavar="SUITE_JSON",
        help="a saved suite.json (same episodes and seed): its rows of the mask setting that --masks leaves out are "
        "kept, with their runs/ files copied (for a change that acts only with or only without the mask)",
    )
    args = ap.parse_args()
    if (args.masks == "both") != (args.reuse is None):
        ap.error("--masks yes|no needs --reuse (the other rows come from it), and --reuse needs --masks yes|no")
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    episodes = 2 if args.quick else args.episodes
    scns = sorted(SUITE.glob("*.toml"))
    if args.only:
        unknown = set(args.only) - {s.stem for s in scns}
        if unknown:
            ap.error(f"--only: no scenario {sorted(unknown)} in {SUITE}")
        scns = [s for s in scns if s.stem in args.only]
    cells = [(s, n, m) for s in scns for n in ("low", "high") for m in (True, False)]
    saved: dict[tuple[str, str, bool], dict[str, Any]] = {}
    if args.reuse:
        src = Path(args.reuse)
        try:
            doc = json.loads(src.read_text())
            saved = {(r["scenario"], r["noise"], bool(r["mask"])): r for r in doc["rows"]}
        except (OSError, ValueError, KeyError, TypeError) as e:
            ap.error(f"--reuse {src}: not a suite.json ({e})")
        if doc.get("meta", {}).get("episodes") != episodes or doc.get("meta", {}).get("seed") != args.seed:
            ap.error(f"--reuse {src}: made with other --episodes/--seed than this run")
    run_mask = {"both": (True, False), "yes": (True,), "no": (False,)}[args.masks]
    t0 = time.perf_counter()
    rows = []
    try:
        from tqdm import tqdm

        it = tqdm(cells, desc="scenario suite", unit="row")
    except ImportError:
        it = cells
    for s, n, m in it:
        if m in run_mask:
            rows.append(run_cell(s, n, m, episodes, args.seed, out, args.threads))
            continue
        key = (s.stem, n, m)
        if key not in saved:
            ap.error(f"--reuse {args.reuse}: no row {key}")
        row = dict(saved[key], reused_from=str(args.reuse))
        name = f"{s.stem}-{n}-{'mask' if m else 'nomask'}.json"
        run = Path(args.reuse).parent / "runs" / name
        if run.exists():
            (out / "runs" / name).write_text(run.read_text())
        rows.append(row)
    verdicts(rows)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    meta = {
        "command": "python scripts/scenario_suite.py " + " ".join(sys.argv[1:]),
        "commit": commit,
        "machine": f"{os.cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "episodes": episodes,
        "seed": args.seed,
        "wall_s": time.perf_counter() - t0,
        "masks_run": args.masks,
        "reused_from": args.reuse,
    }
    (out / "suite.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    md = markdown(rows, meta)
    (out / "README.md").write_text(md)
    plot(rows, out / "suite.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
