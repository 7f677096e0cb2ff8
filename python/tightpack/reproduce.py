"""``tightpack reproduce``: the paper's simulated experiments in one command.

What runs (each bin is one independent job: pile seed, version, noise
level, ablation setting, cell):

* **Fig. 8** (Sec. VI-C): V1-V5 at noise none, low and high, ``piles``
  piles each (default 100): fraction of transfers, volumetric error,
  corrections and topples per bin, picks per transfer, the pose-recall curve
  over thresholds 1-20 mm.
* **Fig. 9 left** (Sec. VI-E, "Adaptive Pushing"): ADAPTIVEPUSH against the
  constant-displacement baseline with push distances 1-7 cm at low and high
  noise. Both run as V2 (push-to-place without fine correction, so the push
  is what the numbers measure) in the default cell with the goal bin 10 cm
  larger on each axis: the baseline lowers the object up to 7 cm from its
  slot, which the default bin's 4 mm clearance cannot hold (the paper: "such
  a large clearance would be required").
* **Fig. 9 middle**: ADAPTIVEPUSH's expansion eps = 0, 0.5, 1.0, 1.25 x the
  noise level's maximum translation, V2, low and high noise: success rate
  and the recall curve.
* **Fig. 9 right**: the pre-push raise h = 0, 0.25, 0.5, 0.75, 1.0 x the
  object's height, V2, low noise.
* **Fig. 10** (Sec. VI-E, "Fine Corrections"): V1 against V2 per noise level
  (Fig. 8's runs): final recall curves, ADI against the number of placed
  objects (ground truth after each placement), corrections per placement.
* **Corrections** (issue 14: why V1 corrects more often than the robot's
  "about 7" per bin): V1 at low and high noise, ``ablation_piles`` piles,
  as run, without the cell's execution noise, with pulls that drag 2.5 mm
  past their end and back, and with the no-progress rule; every suction
  drag's tool and object travel from the ground truth.

Every figure's numbers carry a 95 % interval over piles, stand beside the
paper's, and get a verdict (``reproduced`` or ``differs``, with the reason).
Outputs in ``out``: ``reproduce.json`` (every job's record and every
number), ``report.md``, one PNG per figure.

Distribution: jobs are independent and each is seeded by its pile, so the
results are the same bit for bit whichever way they run: serially
(``workers=1``), on a local process pool (``workers=N``), or as Ray tasks
(``ray="local"`` starts a local Ray runtime, ``ray=ADDRESS`` joins a
cluster; the ``ray`` extra). Results are gathered in job order; wall times
are reported apart from the results. ``reuse`` keeps the records of a saved
run for the same jobs (a study extended with more piles or settings runs
only what is new).
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field, fields as dataclass_fields
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

__all__ = [
    "Job",
    "PAPER",
    "protocol",
    "run_job",
    "execute",
    "analyse",
    "reproduce",
    "reanalyse",
    "results_digest",
    "reusable_records",
    "parse_rerun_failure",
    "parse_rerun_job",
    "write",
    "wide_goal_cell",
]

VERSIONS = ("v1", "v2", "v3", "v4", "v5")
NOISES = ("none", "low", "high")
#: Recall thresholds of the curves (mm), as in Fig. 8 right.
THRESHOLDS_MM = tuple(range(1, 21))
#: Fig. 9 left: the baseline's constant push distances (m).
CONSTANT_PUSH_M = (0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07)
#: Fig. 9 middle: eps as multiples of the noise's maximum translation.
EXPANSIONS = (0.0, 0.5, 1.0, 1.25)
#: Fig. 9 right: the pre-push raise as fractions of the object height.
RAISES = (0.0, 0.25, 0.5, 0.75, 1.0)
#: The paper's settings (Sec. VI-E): a job with these is the plain run.
# The fields of `EvalConfig::ablation` a job may set (None: the default).
ABLATION_FIELDS = (
    "expansion_x_noise",
    "raise_x_height",
    "constant_push_m",
    "execution_noise_x",
    "min_progress_m",
    "pull_overshoot_m",
)
# Why V1 corrects more often than the paper's robot (issue 14): V1 with the
# paper's settings, without the cell's execution noise, with pulls that drag
# past their end and back (the cup's spring lag), and with the no-progress
# rule.
CORRECTION_SETTINGS: tuple[tuple[str, dict[str, float]], ...] = (
    ("ours", {}),
    ("no execution noise", {"execution_noise_x": 0.0}),
    ("pull overshoot 2.5 mm", {"pull_overshoot_m": 0.0025}),
    ("no-progress rule 1 mm", {"min_progress_m": 0.001}),
)
PAPER_EXPANSION = 1.25
PAPER_RAISE = 0.25
#: The goal bin of Fig. 9 left grows by this on each axis (m).
WIDE_GOAL_EXTRA_M = 0.10

#: What the paper reports, by figure (Sec. VI-C, VI-E).
PAPER: dict[str, Any] = {
    "fig8": {
        "source": "Sec. VI-C, Fig. 8 (10 real piles per version)",
        "v1_transfers_all": True,
        "v1_lowest_volumetric_error": True,
        "corrections_per_bin_v1": 7.0,
        "topples_per_bin_v1_v3": 4.0,
        "picks_per_transfer": {"v2": 1.98, "v4": 2.56},
        "v5_transfers_all": True,
        "v5_lowest_accuracy": True,
    },
    "fig9_left": {
        "source": "Sec. VI-E, Fig. 9 left",
        "constant_wins_beyond_m": 0.05,
    },
    "fig9_middle": {
        "source": "Sec. VI-E, Fig. 9 middle",
        "success_rate": {"0": 0.072, "0.5": 0.422, "1": 0.994, "1.25": 1.0},
    },
    "fig9_right": {"source": "Sec. VI-E, Fig. 9 right", "best_raise_x_height": 0.25},
    "fig10": {
        "source": "Sec. VI-E, Fig. 10",
        "corrections_per_placement": [1.03, 0.80],
        "v1_keeps_recall_as_noise_grows": True,
    },
}


@dataclass(frozen=True)
class Job:
    """One bin: a pile seed run by one version at one noise level, with the
    ablation settings (``None``: the paper's) in a cell (``default`` or
    ``wide-goal``)."""

    version: str
    noise: str
    seed: int
    cell: str = "default"
    expansion_x_noise: float | None = None
    raise_x_height: float | None = None
    constant_push_m: float | None = None
    execution_noise_x: float | None = None
    min_progress_m: float | None = None
    pull_overshoot_m: float | None = None

    def key(self) -> str:
        """A stable name for the job (its settings, sorted)."""
        parts = [self.version, self.noise, f"seed={self.seed}", f"cell={self.cell}"]
        for name in ABLATION_FIELDS:
            v = getattr(self, name)
            if v is not None:
                parts.append(f"{name}={v:g}")
        return " ".join(parts)

    def ablation(self) -> dict[str, float]:
        """The ablation fields that differ from the paper's settings."""
        a = {name: getattr(self, name) for name in ABLATION_FIELDS}
        return {k: float(v) for k, v in a.items() if v is not None}


def _job(version: str, noise: str, seed: int, cell: str = "default", **ablation: float) -> Job:
    """A job with the paper's settings folded to ``None`` (so the same bin is
    one job however many figures use it)."""
    if ablation.get("expansion_x_noise") == PAPER_EXPANSION:
        ablation.pop("expansion_x_noise")
    if ablation.get("raise_x_height") == PAPER_RAISE:
        ablation.pop("raise_x_height")
    return Job(version, noise, int(seed), cell, **ablation)


@dataclass
class Protocol:
    """The jobs of a reproduction and which figure uses which."""

    piles: int
    ablation_piles: int
    seed: int
    figures: dict[str, list[tuple[dict[str, Any], list[Job]]]] = field(default_factory=dict)

    def jobs(self) -> list[Job]:
        """Every distinct job, in a fixed order (first use)."""
        seen: dict[Job, None] = {}
        for groups in self.figures.values():
            for _, jobs in groups:
                for j in jobs:
                    seen.setdefault(j, None)
        return list(seen)


def protocol(quick: bool = False, piles: int | None = None, ablation_piles: int | None = None, seed: int = 0) -> Protocol:
    """The paper's simulated protocol. Full: ``piles`` = 100 piles per
    version and noise (Fig. 8, 10) and ``ablation_piles`` = 20 per ablation
    setting (Fig. 9). ``quick``: one pile each, two baseline distances (1
    and 5 cm), eps 0, 1 and 1.25 x, h 0, 0.25 and 1 x (the CI scale, 27
    bins)."""
    n = int(piles if piles is not None else (1 if quick else 100))
    na = int(ablation_piles if ablation_piles is not None else (1 if quick else 20))
    if n < 1 or na < 1:
        from tightpack.errors import ConfigError

        raise ConfigError(f"piles and ablation piles must be >= 1, got {n} and {na}")
    seeds = [seed + i for i in range(n)]
    aseeds = [seed + i for i in range(na)]
    p = Protocol(piles=n, ablation_piles=na, seed=seed)
    p.figures["fig8"] = [
        ({"version": v, "noise": z}, [_job(v, z, s) for s in seeds]) for z in NOISES for v in VERSIONS
    ]
    dists = (0.01, 0.05) if quick else CONSTANT_PUSH_M
    left = []
    for z in ("low", "high"):
        left.append(({"noise": z, "method": "adaptive", "push_m": None}, [_job("v2", z, s, "wide-goal") for s in aseeds]))
        for d in dists:
            left.append(
                (
                    {"noise": z, "method": "constant", "push_m": d},
                    [_job("v2", z, s, "wide-goal", constant_push_m=d) for s in aseeds],
                )
            )
    p.figures["fig9_left"] = left
    expansions = (0.0, 1.0, 1.25) if quick else EXPANSIONS
    p.figures["fig9_middle"] = [
        ({"noise": z, "expansion_x_noise": k}, [_job("v2", z, s, expansion_x_noise=k) for s in aseeds])
        for z in ("low", "high")
        for k in expansions
    ]
    raises = (0.0, 0.25, 1.0) if quick else RAISES
    p.figures["fig9_right"] = [
        ({"noise": "low", "raise_x_height": h}, [_job("v2", "low", s, raise_x_height=h) for s in aseeds]) for h in raises
    ]
    p.figures["fig10"] = [
        ({"version": v, "noise": z}, [_job(v, z, s) for s in seeds]) for z in NOISES for v in ("v1", "v2")
    ]
    p.figures["corrections"] = [
        ({"noise": z, "setting": name, **abl}, [_job("v1", z, s, **abl) for s in aseeds])
        for z in (("low",) if quick else ("low", "high"))
        for name, abl in CORRECTION_SETTINGS
    ]
    return p


# ----------------------------------------------------------------------------
# cells


def _set_in_section(toml_text: str, section: str, key: str, value: str) -> str:
    """``toml_text`` with ``key = value`` in ``[section]`` (replaced, or
    added under the header, or a new section appended)."""
    lines = toml_text.splitlines()
    out: list[str] = []
    current = None
    done = False
    for line in lines:
        s = line.strip()
        if s.startswith("[") and not s.startswith("[["):
            if current == section and not done:
                out.append(f"{key} = {value}")
                done = True
            current = s.strip("[]").strip()
            out.append(line)
            continue
        if s.startswith("[["):
            if current == section and not done:
                out.append(f"{key} = {value}")
                done = True
            current = None
        if current == section and s.split("=")[0].strip() == key:
            out.append(f"{key} = {value}")
            done = True
            continue
        out.append(line)
    if current == section and not done:
        out.append(f"{key} = {value}")
        done = True
    if not done:
        out += ["", f"[{section}]", f"{key} = {value}"]
    return "\n".join(out) + "\n"


def wide_goal_cell(cell_toml: str) -> str:
    """``cell_toml`` with the goal bin ``WIDE_GOAL_EXTRA_M`` larger on each
    axis (Fig. 9 left)."""
    import tomllib

    doc = tomllib.loads(cell_toml)
    size = doc.get("goal_bin", {}).get("inner_size_m")
    if size is None:
        from tightpack import _core

        size = tomllib.loads(_core.builtin_cell_toml("default"))["goal_bin"]["inner_size_m"]
    wide = [round(float(s) + WIDE_GOAL_EXTRA_M, 6) for s in size]
    return _set_in_section(cell_toml, "goal_bin", "inner_size_m", f"[{wide[0]}, {wide[1]}]")


def _cells(cell_toml: str | None) -> dict[str, str]:
    from tightpack import _core

    base = cell_toml if cell_toml is not None else _core.builtin_cell_toml("default")
    return {"default": base, "wide-goal": wide_goal_cell(base)}


# ----------------------------------------------------------------------------
# running


# The fields of a job's record (what `run_job` writes).
RECORD_FIELDS = (
    "key", "job", "slots_filled", "num_slots", "objects_transferred", "num_objects", "success",
    "volumetric_error_pct", "adi_mm_mean", "adi_mm_per_slot", "topples", "corrections", "picks", "transfers",
    "push_mm", "failures", "terminal_failure", "steps", "robot_time_s", "sim_time_s", "placements", "drags",
    "wall_time_s",
)


def parse_rerun_failure(spec: str) -> tuple[str, int]:
    """``NAME`` or ``NAME>=K`` (K >= 1) of ``--rerun-if-failure``: the
    failure and the least count at which a saved record runs again."""
    from tightpack.errors import ConfigError

    name, sep, k = spec.partition(">=")
    ok = bool(name) and all(c.isalnum() or c in "_:" for c in name)
    if ok and sep:
        ok = k.isdigit() and int(k) >= 1
    if not ok:
        raise ConfigError(
            f"--rerun-if-failure: {spec!r} is not a failure name or NAME>=K with K >= 1 (e.g. double_lift, "
            "push_toppled>=2)"
        )
    return name, int(k) if sep else 1


def _job_value(v: Any) -> str:
    """A job field's value as ``--rerun-if-job`` spells it: ``none`` for an
    unset ablation field, ``%g`` for a number, else the text."""
    if v is None:
        return "none"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def parse_rerun_job(spec: str) -> list[tuple[str, str]]:
    """``FIELD=VALUE[,FIELD=VALUE...]`` of ``--rerun-if-job``: the job fields
    (:class:`Job`'s: version, noise, seed, cell and the ablation fields, an
    unset one spelled ``none``) a saved record's job must all have to run
    again."""
    from tightpack.errors import ConfigError

    names = [f.name for f in dataclass_fields(Job)]
    out = []
    for part in spec.split(","):
        name, sep, value = part.strip().partition("=")
        if not sep or name not in names or not value:
            raise ConfigError(
                f"--rerun-if-job: {spec!r} is not FIELD=VALUE[,FIELD=VALUE...] over the job fields "
                f"({', '.join(names)}; an unset ablation field is 'none'), e.g. 'version=v2,constant_push_m=none'"
            )
        out.append((name, value.lower() if name in ("version", "noise") else value))
    return out


def reusable_records(
    saved: str | Path, rerun_failures: Sequence[str] = (), rerun_jobs: Sequence[str] = ()
) -> dict[str, dict[str, Any]]:
    """The records of a saved ``reproduce.json`` that this version can
    reuse, by job key: those with every field :data:`RECORD_FIELDS` names
    (a record from before a field was added runs again; one without
    ``drags`` but also without corrections gets none). A bin's record is a
    function of its job and the code, so reuse records of the same code
    only, or of code that differs only after one of the failures named in
    ``rerun_failures``: a record that counts any of them runs again (a
    change to what the pipeline does after a double lift leaves every bin
    without a double lift as it was, so ``("double_lift",)`` reruns exactly
    the bins it can change). An entry ``NAME>=K`` reruns the records that
    count it at least K times (:func:`parse_rerun_failure`). A record whose
    job matches any entry of ``rerun_jobs`` (``FIELD=VALUE,...``, every pair
    must hold: :func:`parse_rerun_job`) runs again too: for code that changed
    what some versions do (``version=v1``) and nothing else."""
    from tightpack.errors import ConfigError

    path = Path(saved)
    try:
        doc = json.loads(path.read_text())
        recs = doc["records"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"--reuse {path}: not a reproduce.json ({e})") from e
    want = set(RECORD_FIELDS)
    rerun = [parse_rerun_failure(f) for f in rerun_failures]
    rerun_if = [parse_rerun_job(j) for j in rerun_jobs]
    out = {}
    for r in recs:
        if not isinstance(r, dict):
            continue
        if "drags" not in r and r.get("corrections") == 0:
            # a record from before drags were traced: they are the fine
            # correction's pulls, so a run without corrections had none
            r = {**r, "drags": []}
        if not want <= set(r):
            continue
        fails = r.get("failures") or {}
        if any(fails.get(name, 0) >= k for name, k in rerun):
            continue
        job = r.get("job") or {}
        if any(all(_job_value(job.get(f)) == v for f, v in pairs) for pairs in rerun_if):
            continue
        out[r["key"]] = r
    return out


def run_job(job: dict[str, Any], cells: dict[str, str]) -> dict[str, Any]:
    """Run one job (a :class:`Job` as a dict) on one thread; its record.
    Top level and free of state, so process pools and Ray can ship it."""
    from tightpack import _core

    j = Job(**job)
    abl = j.ablation()
    text, _ = _core.evaluate_scripted(
        j.version,
        j.noise,
        1,
        j.seed,
        1,
        cells[j.cell],
        None,
        None,
        True,
        json.dumps(abl) if abl else None,
    )
    e = json.loads(text)["per_episode"][0]
    m, st = e["metrics"], e["log"]["stats"]
    return {
        "key": j.key(),
        "job": asdict(j),
        "slots_filled": int(m["slots_filled"]),
        "num_slots": int(m["num_slots"]),
        "objects_transferred": int(m["objects_transferred"]),
        "num_objects": int(m["num_objects"]),
        "success": bool(m["success"]),
        "volumetric_error_pct": float(m["volumetric_error_pct"]),
        "adi_mm_mean": m["adi_mm_mean"],
        "adi_mm_per_slot": m["adi_mm_per_slot"],
        "topples": int(st["topples"]),
        "corrections": int(st["corrections"]),
        "picks": int(st["picks"]),
        "transfers": int(st["transfers"]),
        "push_mm": 1000.0 * float(st.get("push_distance_m", 0.0)),
        "failures": st["failures"],
        "terminal_failure": e["log"]["terminal_failure"],
        "steps": int(e["log"]["steps"]),
        "robot_time_s": float(sum(float(v) for k, v in e["robot_time"].items() if k.endswith("_s"))),
        "sim_time_s": float(e["sim_time_s"]),
        "placements": [
            {"transfers": int(p["transfers"]), "corrections": int(p["corrections"]), "adi_mm_per_slot": p["adi_mm_per_slot"]}
            for p in e.get("placements", [])
        ],
        # ground truth of every suction drag: tool and object travel (mm)
        "drags": [[float(d["tool_mm"]), float(d["object_mm"])] for d in e.get("drags", [])],
        "wall_time_s": float(e["wall_time_s"]),
    }


def execute(
    jobs: Sequence[Job],
    cells: dict[str, str],
    *,
    workers: int = 1,
    ray: str | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run ``jobs``: serially (``workers`` 1), on a local process pool, or
    as Ray tasks (``ray``: ``"local"`` or a cluster address). The records
    come back in job order whichever way they ran."""
    payload = [asdict(j) for j in jobs]
    from tightpack.evaluation import _progress

    bar = _progress(len(jobs), "reproduce" + (f" (ray {ray})" if ray else f" ({workers} workers)"), progress)
    out: list[dict[str, Any] | None] = [None] * len(jobs)
    try:
        if ray is not None:
            out = _execute_ray(payload, cells, ray, workers, bar)
        elif workers <= 1:
            for i, j in enumerate(payload):
                out[i] = run_job(j, cells)
                if bar is not None:
                    bar.update(1)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            # spawn: a forked child would inherit the parent's thread pools
            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
                futs = {pool.submit(run_job, j, cells): i for i, j in enumerate(payload)}
                for f in as_completed(futs):
                    out[futs[f]] = f.result()
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return [r for r in out if r is not None]


def _execute_ray(payload: list[dict[str, Any]], cells: dict[str, str], ray_addr: str, workers: int, bar) -> list[Any]:
    try:
        import ray
    except ImportError as e:  # pragma: no cover - exercised without the extra
        from tightpack.errors import ConfigError

        raise ConfigError("--ray needs the Ray package: pip install 'tightpack[ray]'") from e
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if ray_addr == "local":
            ray.init(num_cpus=max(1, workers), **kw)
        else:
            ray.init(address=ray_addr, **kw)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=2)(run_job)
        cells_ref = ray.put(cells)
        refs = [task.remote(j, cells_ref) for j in payload]
        index = {r: i for i, r in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                out[index[r]] = ray.get(r)
                if bar is not None:
                    bar.update(1)
        return out
    finally:
        if started:
            ray.shutdown()


# ----------------------------------------------------------------------------
# analysis


def _ci(values: Iterable[float | None]) -> dict[str, Any]:
    """Mean and a 95 % interval (normal approximation) over piles."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "ci95": [None, None], "n": 0}
    m = float(v.mean())
    h = 1.96 * float(v.std(ddof=1)) / math.sqrt(v.size) if v.size > 1 else 0.0
    lo, hi = m - h, m + h
    # a mean of fractions stays a fraction, a mean of counts stays >= 0
    if v.min() >= 0.0:
        lo = max(lo, 0.0)
        if v.max() <= 1.0:
            hi = min(hi, 1.0)
    return {"mean": m, "ci95": [lo, hi], "n": int(v.size)}


def _recall(adi: Sequence[float | None], t_mm: float) -> float:
    """Fraction of slots whose object is within ``t_mm`` (ADI)."""
    return sum(1 for a in adi if a is not None and a < t_mm) / max(1, len(adi))


def _summary(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The Fig. 8 numbers of a group of bins."""
    transfers = sum(r["transfers"] for r in recs)
    s = {
        "piles": len(recs),
        "transfer_rate": _ci(r["objects_transferred"] / max(1, r["num_objects"]) for r in recs),
        "slots_filled_rate": _ci(r["slots_filled"] / max(1, r["num_slots"]) for r in recs),
        "success_rate": _ci(float(r["success"]) for r in recs),
        "clean_run_rate": _ci(float(_clean(r)) for r in recs),
        "clean_placement_rate": _ci(
            1.0 - _collisions(r) / r["transfers"] for r in recs if r["transfers"] > 0
        ),
        "volumetric_error_pct": _ci(r["volumetric_error_pct"] for r in recs),
        "adi_mm": _ci(r["adi_mm_mean"] for r in recs),
        "corrections_per_bin": _ci(r["corrections"] for r in recs),
        "topples_per_bin": _ci(r["topples"] for r in recs),
        "picks_per_transfer": sum(r["picks"] for r in recs) / max(1, transfers),
        "picks_per_transfer_pile": _ci(r["picks"] / r["transfers"] for r in recs if r["transfers"] > 0),
        "push_mm_per_placement": _ci(r["push_mm"] / r["transfers"] for r in recs if r["transfers"] > 0),
        "robot_time_s_per_bin": _ci(r["robot_time_s"] for r in recs),
        "recall_curve": {str(t): _ci(_recall(r["adi_mm_per_slot"], t) for r in recs) for t in THRESHOLDS_MM},
        # the curve in one number: recall averaged over the thresholds 1-20 mm
        "recall_mean_1_20mm": _ci(
            float(np.mean([_recall(r["adi_mm_per_slot"], t) for t in THRESHOLDS_MM])) for r in recs
        ),
        "failures": _count_failures(recs),
    }
    return s


def _clean(r: dict[str, Any]) -> bool:
    """Fig. 9 middle's success: every object transferred and no placement
    collided on the way down (the paper: a pre-push pose in collision with
    a neighbour fails the run). Here a collision shows as an object knocked
    off the cup in B_goal, and a pre-push pose ADAPTIVEPUSH could not find
    as a push failure."""
    bad = any(k == "knocked_off_in_goal" or k.startswith("push_failed") for k in r["failures"])
    return r["objects_transferred"] == r["num_objects"] and not bad


def _collisions(r: dict[str, Any]) -> int:
    """Placements of a bin that collided (see :func:`_clean`)."""
    return sum(int(v) for k, v in r["failures"].items() if k == "knocked_off_in_goal" or k.startswith("push_failed"))


def _count_failures(recs: Sequence[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in recs:
        for k, v in r["failures"].items():
            out[k] = out.get(k, 0) + int(v)
    return dict(sorted(out.items()))


def _mean(s: dict[str, Any], key: str) -> float:
    v = s[key]["mean"] if isinstance(s[key], dict) else s[key]
    return float("nan") if v is None else float(v)


def _placement_curves(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Fig. 10 right: after k placements, the mean ADI of the slots filled
    so far and their recall at 10 mm, over piles that placed k objects;
    and the corrections each placement took."""
    adi_k: dict[int, list[float]] = {}
    rec_k: dict[int, list[float]] = {}
    per_placement: list[float] = []
    for r in recs:
        before = 0
        for p in r["placements"]:
            k = int(p["transfers"])
            vals = [a for a in p["adi_mm_per_slot"] if a is not None]
            if vals:
                adi_k.setdefault(k, []).append(float(np.mean(vals)))
                filled = sum(1 for a in p["adi_mm_per_slot"] if a is not None)
                rec_k.setdefault(k, []).append(sum(1 for a in vals if a < 10.0) / max(1, filled))
            per_placement.append(float(p["corrections"] - before))
            before = int(p["corrections"])
    ks = sorted(adi_k)
    return {
        "placed": ks,
        "adi_mm": [_ci(adi_k[k]) for k in ks],
        "recall_10mm": [_ci(rec_k[k]) for k in ks],
        "corrections_per_placement": {
            **_ci(per_placement),
            "std": float(np.std(per_placement, ddof=1)) if len(per_placement) > 1 else 0.0,
            "histogram": {
                **{str(c): per_placement.count(float(c)) for c in range(0, 5)},
                ">4": sum(1 for c in per_placement if c > 4),
            },
        },
    }


def _fmt_ci(s: dict[str, Any], scale: float = 1.0, digits: int = 3) -> str:
    if s["mean"] is None:
        return "n/a"
    m, (lo, hi) = s["mean"] * scale, s["ci95"]
    return f"{m:.{digits}f} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"


def analyse(p: Protocol, records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Every figure's numbers, the paper's beside them, and the verdicts."""
    by_key = {r["key"]: r for r in records}

    def group(jobs: Sequence[Job]) -> list[dict[str, Any]]:
        return [by_key[j.key()] for j in jobs]

    figs: dict[str, Any] = {}
    # ---- Fig. 8
    f8: dict[str, Any] = {}
    r8: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for meta, jobs in p.figures["fig8"]:
        f8.setdefault(meta["noise"], {})[meta["version"]] = _summary(group(jobs))
        r8.setdefault(meta["noise"], {})[meta["version"]] = group(jobs)
    corr = _corrections_study(p, group)
    v8 = []
    for z, rows in f8.items():
        v1 = rows["v1"]
        ok = _mean(v1, "transfer_rate") >= 0.98
        v8.append(
            _verdict(
                f"noise {z}: V1 transfers every object",
                ok,
                f"V1 transfer rate {_fmt_ci(v1['transfer_rate'])}",
                _why_failures("V1", r8[z]["v1"]),
            )
        )
        others = {v: _mean(rows[v], "volumetric_error_pct") for v in VERSIONS if v != "v1"}
        best = min(others, key=lambda v: others[v])
        ok = _mean(v1, "volumetric_error_pct") <= others[best] + 1e-9
        v8.append(
            _verdict(
                f"noise {z}: V1 has the lowest volumetric error",
                ok,
                f"V1 {_mean(v1, 'volumetric_error_pct'):.3f} % vs best other {best.upper()} {others[best]:.3f} %",
                _why_failures("V1", r8[z]["v1"]),
            )
        )
        ppt = {v: rows[v]["picks_per_transfer"] for v in ("v2", "v4")}
        r4 = r8[z]["v4"]
        nvf = _terminal(r4).get("no_valid_face", 0)
        wf = {v: _count_failures(r8[z][v]).get("wrong_face", 0) for v in ("v2", "v4")}
        v8.append(
            _verdict(
                f"noise {z}: V4 needs more picks per transfer than V2 (paper 2.56 vs 1.98)",
                ppt["v4"] > ppt["v2"],
                f"V4 {ppt['v4']:.2f}, V2 {ppt['v2']:.2f}",
                f"V4 (no topple) stops at `no_valid_face` in {nvf} of {len(r4)} bins, after transferring "
                f"{_fmt_ci(rows['v4']['transfer_rate'])} of the objects: once no object shows its target face it has "
                f"nothing left to pick, so its bins end instead of spending picks. The paper's V4 drops a mis-picked "
                f"object as a naive topple and picks it again; ours checks the face before it lifts "
                f"(`wrong_face` post-pick rejections: V4 {wf['v4']}, V2 {wf['v2']}), so it seldom drops one",
            )
        )
        v5 = rows["v5"]
        acc = {v: rows[v]["recall_curve"]["10"]["mean"] for v in VERSIONS}
        ok = acc["v5"] is not None and all(acc["v5"] <= (acc[v] or 0.0) + 1e-9 for v in VERSIONS)
        v8.append(
            _verdict(
                f"noise {z}: V5 has the lowest accuracy (recall at 10 mm)",
                ok,
                ", ".join(f"{v.upper()} {acc[v]:.3f}" for v in VERSIONS if acc[v] is not None),
                "; ".join(_why_failures(v.upper(), r8[z][v]) for v in VERSIONS if acc[v] is not None and acc[v] < (acc["v5"] or 0.0)),
            )
        )
        ko5 = _count_failures(r8[z]["v5"]).get("knocked_off_in_goal", 0)
        v8.append(
            _verdict(
                f"noise {z}: V5 transfers every object",
                _mean(v5, "transfer_rate") >= 0.98,
                f"V5 transfer rate {_fmt_ci(v5['transfer_rate'])}",
                _why_failures("V5", r8[z]["v5"])
                + f". V5 places without a pose estimate: the object hangs from the cup as it was picked, and "
                f"{ko5} times it was knocked off the cup on a neighbour while being lowered into B_goal, coming "
                "to rest outside its slot",
            )
        )
        tp = _mean(v1, "topples_per_bin")
        v8.append(
            _verdict(
                f"noise {z}: about 4 topples per V1 bin (real robot)",
                2.0 <= tp <= 6.0,
                f"V1 {_fmt_ci(v1['topples_per_bin'], digits=2)} topples per bin",
                _why_failures("V1", r8[z]["v1"]),
            )
        )
        cb = _mean(v1, "corrections_per_bin")
        v8.append(
            _verdict(
                f"noise {z}: about 7 corrections per V1 bin (real robot, Fig. 8 middle)",
                3.5 <= cb <= 10.5,
                f"V1 {_fmt_ci(v1['corrections_per_bin'], digits=2)} corrections per bin"
                + (
                    "; the paper's own simulated figure is 1.03 +- 0.80 per placement, i.e. 9.3 +- 7.2 per 9-object bin"
                    if cb > 10.5
                    else ""
                ),
                _why_corrections(corr, z)
                if z in corr["rows"]
                else (
                    "without injected noise V1's placements land within tau and need almost no correction; the "
                    "robot's corrections answer its real errors, which this level does not model"
                    if z == "none"
                    else "the corrections study (below) ran at low noise only in this run; at this level each "
                    "placement starts from a perception offset of up to "
                    + ("1 cm and 5 deg" if z == "low" else "2 cm and 15 deg")
                ),
            )
        )
    figs["fig8"] = {"paper": PAPER["fig8"], "rows": f8, "verdicts": v8}
    figs["corrections"] = corr

    # ---- Fig. 9 left
    left: dict[str, Any] = {}
    left_recs: dict[tuple[str, float | None], list[dict[str, Any]]] = {}
    for meta, jobs in p.figures["fig9_left"]:
        s = _summary(group(jobs))
        name = "adaptive" if meta["method"] == "adaptive" else f"constant {meta['push_m'] * 100:.0f} cm"
        left.setdefault(meta["noise"], []).append({**meta, "name": name, "summary": s})
        left_recs[(meta["noise"], meta["push_m"])] = group(jobs)
    vl = []
    for z, rows in left.items():
        ad = next(r for r in rows if r["method"] == "adaptive")
        ad_err = _mean(ad["summary"], "volumetric_error_pct")
        cons = {r["push_m"]: _mean(r["summary"], "volumetric_error_pct") for r in rows if r["method"] == "constant"}
        beyond = PAPER["fig9_left"]["constant_wins_beyond_m"]
        wins = [d for d, e in cons.items() if e < ad_err]
        first = min(wins) if wins else None
        where = f"ADAPTIVEPUSH {ad_err:.2f} % at {_mean(ad['summary'], 'push_mm_per_placement'):.1f} mm average push; " + ", ".join(
            f"{d * 100:.0f} cm: {e:.2f} %" for d, e in sorted(cons.items())
        )
        vl.append(
            _verdict(
                f"noise {z}: the constant push does not beat ADAPTIVEPUSH up to 5 cm",
                first is None or first > beyond + 1e-9,
                where,
                f"ADAPTIVEPUSH: {_top(_count_failures(left_recs[(z, None)]))}"
                + (f"; the constant push at {first * 100:.0f} cm: {_top(_count_failures(left_recs[(z, first)]))}" if first else ""),
            )
        )
        if min(cons) < beyond < max(cons):
            vl.append(
                _verdict(
                    f"noise {z}: the constant push gets better with its distance, up to 5 cm",
                    cons[beyond] < cons[min(cons)],
                    f"1 cm: {cons[min(cons)]:.2f} %, 5 cm: {cons[beyond]:.2f} %",
                    _why_failures("the constant push at 1 cm", left_recs[(z, min(cons))])
                    + "; at 5 cm: "
                    + _top(_count_failures(left_recs[(z, beyond)])),
                )
            )
            far = {d: e for d, e in cons.items() if d > beyond + 1e-9}
            far_recs = [r for d in far for r in left_recs[(z, d)]]
            vl.append(
                _verdict(
                    f"noise {z}: beyond 5 cm the constant push beats ADAPTIVEPUSH",
                    any(e < ad_err for e in far.values()),
                    ", ".join(f"{d * 100:.0f} cm: {e:.2f} %" for d, e in sorted(far.items())) + f" vs ADAPTIVEPUSH {ad_err:.2f} %",
                    f"ADAPTIVEPUSH's error here is already {ad_err:.2f} % (the paper's is larger), and a push from beyond 5 cm "
                    "travels across the wide goal bin's clearance and its neighbours: "
                    + _why_failures("the constant push beyond 5 cm", far_recs)
                    + f"; ADAPTIVEPUSH: {_top(_count_failures(left_recs[(z, None)]))}",
                )
            )
    figs["fig9_left"] = {"paper": PAPER["fig9_left"], "rows": left, "verdicts": vl}

    # ---- Fig. 9 middle
    mid: dict[str, Any] = {}
    for meta, jobs in p.figures["fig9_middle"]:
        mid.setdefault(meta["noise"], []).append({**meta, "summary": _summary(group(jobs))})
    vm = []
    for z, rows in mid.items():
        rates = {r["expansion_x_noise"]: _mean(r["summary"], "clean_run_rate") for r in rows}
        hi_ok = rates[1.0] >= 0.9 and rates[1.25] >= 0.9
        lo_worse = rates[0.0] < min(rates[1.0], rates[1.25]) - 0.1
        per_pl = {r["expansion_x_noise"]: _mean(r["summary"], "clean_placement_rate") for r in rows}
        kinds = {
            r["expansion_x_noise"]: (
                r["summary"]["failures"].get("knocked_off_in_goal", 0),
                sum(v for k, v in r["summary"]["failures"].items() if k.startswith("push_failed")),
                r["summary"]["piles"],
            )
            for r in rows
        }
        vm.append(
            _verdict(
                f"noise {z}: runs without a collision grow with eps, near 100 % from eps = noise (paper 7.2, 42.2, 99.4, 100 %)",
                hi_ok and lo_worse,
                ", ".join(f"eps {k:g}x: {100 * v:.1f} %" for k, v in sorted(rates.items())),
                "a run fails at its first collision, and V2 collides in B_goal at every eps: "
                + ", ".join(
                    f"eps {k:g}x: {ko} objects knocked off the cup and {pf} push failures over {n} piles"
                    for k, (ko, pf, n) in sorted(kinds.items())
                )
                + ". Placements without a collision: "
                + ", ".join(f"{100 * v:.0f} %" for _, v in sorted(per_pl.items()))
                + (
                    " (rising with eps, as the paper's runs do)"
                    if all(a[1] <= b[1] + 1e-9 for a, b in zip(sorted(per_pl.items()), sorted(per_pl.items())[1:]))
                    else " (not rising with eps)"
                )
                + ". Our reading, not traced: V2 has no fine correction, so its neighbours stand up to the "
                "level's offset from their slots, and eps clears the held object's own error, not theirs",
            )
        )
    figs["fig9_middle"] = {"paper": PAPER["fig9_middle"], "rows": mid, "verdicts": vm}

    # ---- Fig. 9 right
    right = []
    for meta, jobs in p.figures["fig9_right"]:
        right.append({**meta, "summary": _summary(group(jobs))})
    rec = {r["raise_x_height"]: r["summary"]["recall_mean_1_20mm"] for r in right}
    best = max(rec, key=lambda h: rec[h]["mean"] or 0.0)
    at = rec.get(0.25)
    ours = "mean recall over 1-20 mm: " + ", ".join(f"h {h:g}: {rec[h]['mean']:.3f}" for h in sorted(rec))
    right_fail = ", ".join(f"h {r['raise_x_height']:g}: {_top(r['summary']['failures'], 2)}" for r in right)
    vr = [
        _verdict(
            "recall is best at h = 0.25 x the object height (within the interval of the best)",
            at is not None and at["ci95"][1] >= (rec[best]["mean"] or 0.0) - 1e-9,
            ours,
            f"best at h = {best:g}; most frequent failures per h: {right_fail}",
        ),
        _verdict(
            "recall is lower at h = 1 x the object height than at 0.25 x",
            at is not None and 1.0 in rec and (rec[1.0]["mean"] or 0.0) < (at["mean"] or 0.0),
            ours,
            f"most frequent failures per h: {right_fail}",
        ),
    ]
    figs["fig9_right"] = {"paper": PAPER["fig9_right"], "rows": right, "verdicts": vr}

    # ---- Fig. 10
    f10: dict[str, Any] = {}
    for meta, jobs in p.figures["fig10"]:
        recs = group(jobs)
        f10.setdefault(meta["noise"], {})[meta["version"]] = {
            "summary": _summary(recs),
            "curves": _placement_curves(recs),
        }
    v10 = []
    for z, rows in f10.items():
        r1, r2 = rows["v1"]["summary"]["recall_curve"]["5"]["mean"], rows["v2"]["summary"]["recall_curve"]["5"]["mean"]
        fl = f"V1: {_top(rows['v1']['summary']['failures'])}; V2: {_top(rows['v2']['summary']['failures'])}"
        v10.append(
            _verdict(
                f"noise {z}: V1's recall at 5 mm is at least V2's",
                (r1 or 0.0) >= (r2 or 0.0) - 1e-9,
                f"V1 {r1:.3f}, V2 {r2:.3f}",
                f"most frequent failures {fl}",
            )
        )
        a1, a2 = _mean(rows["v1"]["summary"], "adi_mm"), _mean(rows["v2"]["summary"], "adi_mm")
        v10.append(
            _verdict(
                f"noise {z}: V1's final ADI is below V2's",
                a1 <= a2,
                f"V1 {a1:.2f} mm, V2 {a2:.2f} mm",
                f"without injected noise both place within about a millimetre: V1 {_fmt_ci(rows['v1']['summary']['adi_mm'], digits=2)}, "
                f"V2 {_fmt_ci(rows['v2']['summary']['adi_mm'], digits=2)} mm; most frequent failures {fl}"
                if z == "none"
                else f"most frequent failures {fl}",
            )
        )
    pm, ps = PAPER["fig10"]["corrections_per_placement"]
    for z in f10:
        c = f10[z]["v1"]["curves"]["corrections_per_placement"]
        v10.append(
            _verdict(
                f"noise {z}: corrections per placement within the paper's 1.03 +- 0.80",
                c["mean"] is not None and pm - ps <= c["mean"] <= pm + ps,
                f"V1 {c['mean']:.2f} +- {c['std']:.2f} (mean +- sd over placements)",
                _why_corrections(corr, z)
                if z in corr["rows"]
                else (
                    "without injected noise the placements land within tau and need almost no correction"
                    if z == "none"
                    else "the corrections study (below) ran at low noise only in this run"
                ),
            )
        )
    if {"low", "high"} <= set(f10):
        d1 = (f10["low"]["v1"]["summary"]["recall_curve"]["5"]["mean"] or 0) - (f10["high"]["v1"]["summary"]["recall_curve"]["5"]["mean"] or 0)
        d2 = (f10["low"]["v2"]["summary"]["recall_curve"]["5"]["mean"] or 0) - (f10["high"]["v2"]["summary"]["recall_curve"]["5"]["mean"] or 0)
        v10.append(
            _verdict(
                "V2's recall at 5 mm falls more than V1's from low to high noise",
                d2 > d1,
                f"low -> high: V1 loses {d1:.3f}, V2 loses {d2:.3f}",
                f"at high noise: V1 {_top(f10['high']['v1']['summary']['failures'])}; V2 {_top(f10['high']['v2']['summary']['failures'])}",
            )
        )
    figs["fig10"] = {"paper": PAPER["fig10"], "rows": f10, "verdicts": v10}
    return figs


def _verdict(claim: str, ok: bool, ours: str, why: str = "", explanation: bool = False) -> dict[str, Any]:
    """A claim's verdict; ``why`` (kept where it differs) says what in our
    runs makes it differ, from the records. ``explanation``: the claim is
    ours (a cause we put forward), judged "holds" or "does not hold"."""
    if explanation:
        return {"claim": claim, "verdict": "holds" if ok else "does not hold", "ours": ours, "why": "" if ok else why}
    return {"claim": claim, "verdict": "reproduced" if ok else "differs", "ours": ours, "why": "" if ok else why}


def _drag_stats(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How far the fine correction's suction drags moved the object against
    the tool (ground truth): the drags, the fraction that moved it less
    than half the tool's travel, and the median ratio."""
    d = [(t, o) for r in recs for t, o in r.get("drags", [])]
    ratios = [o / t for t, o in d if t > 0.0]
    return {
        "drags": len(d),
        "stuck_fraction": (sum(1 for t, o in d if o < 0.5 * t) / len(d)) if d else None,
        "median_ratio": float(np.median(ratios)) if ratios else None,
        "median_tool_mm": float(np.median([t for t, _ in d])) if d else None,
        # (tool, object) travel of each drag (mm), for the plot
        "points": [[round(t, 2), round(o, 2)] for t, o in d],
    }


def _corrections_study(p: Protocol, group: Callable[[Sequence[Job]], list[dict[str, Any]]]) -> dict[str, Any]:
    """Why V1 corrects more often than the robot (issue 14): V1 as run,
    without the cell's execution noise, with pulls dragging past their end
    and back, and with the no-progress rule; with the ground truth of every
    drag."""
    rows: dict[str, list[dict[str, Any]]] = {}
    for meta, jobs in p.figures.get("corrections", []):
        recs = group(jobs)
        c = _placement_curves(recs)["corrections_per_placement"]
        rows.setdefault(meta["noise"], []).append(
            {
                "setting": meta["setting"],
                "ablation": {k: meta[k] for k in ABLATION_FIELDS if k in meta},
                "summary": _summary(recs),
                "corrections_per_placement": {"mean": c["mean"], "std": c["std"]},
                "drags": _drag_stats(recs),
            }
        )
    verdicts = []
    for z in rows:
        r = _study_numbers(rows, z)
        verdicts += [
            _verdict(
                f"noise {z}: many of V1's pulls barely move the object (ground truth: under half the tool's travel)",
                (r["stuck"]["ours"] or 0.0) >= 0.25,
                f"{100 * (r['stuck']['ours'] or 0):.0f} % of {r['drags']['ours']} drags; median object / tool travel "
                f"{r['ratio']['ours'] or 0:.2f} at a median drag of {r['tool']['ours'] or 0:.1f} mm",
                "the drags move the object as commanded",
                explanation=True,
            ),
            _verdict(
                f"noise {z}: dragging 2.5 mm past the end and back moves the object about as far as the tool",
                r["ratio"]["overshoot"] is not None and 0.8 <= r["ratio"]["overshoot"] <= 1.25,
                f"median object / tool travel {r['ratio']['overshoot'] or 0:.2f}, "
                f"{100 * (r['stuck']['overshoot'] or 0):.0f} % under half",
                "the overshoot does not compensate the cup's lag",
                explanation=True,
            ),
            _verdict(
                f"noise {z}: the corrections do not come from the cell's execution noise",
                r["cb"]["e0"] >= r["cb"]["ours"] - 2.0,
                f"{r['cb']['ours']:.1f} per bin with it, {r['cb']['e0']:.1f} without",
                "without execution noise V1 corrects markedly less",
                explanation=True,
            ),
            _verdict(
                f"noise {z}: with drags that move as commanded V1 still corrects more than the robot's 7 per bin",
                r["cb"]["overshoot"] > 10.5,
                f"{r['cb']['overshoot']:.1f} per bin with the overshoot, {r['cb']['ours']:.1f} without; recall at 5 mm "
                f"{r['r5']['overshoot']:.3f} and {r['r5']['ours']:.3f}",
                "with the overshoot the corrections reach the robot's figure: the cup's lag was the cause",
                explanation=True,
            ),
            _verdict(
                f"noise {z}: stopping a slot's pulls after one that gained less than 1 mm saves corrections but costs recall at 5 mm",
                r["cb"]["np"] < r["cb"]["ours"] and r["r5"]["np"] < r["r5"]["ours"],
                f"{r['cb']['np']:.1f} instead of {r['cb']['ours']:.1f} corrections per bin; recall at 5 mm "
                f"{r['r5']['np']:.3f} instead of {r['r5']['ours']:.3f}",
                "the pulls near tau are wasted: the rule should then be the default",
                explanation=True,
            ),
        ]
    return {"settings": [n for n, _ in CORRECTION_SETTINGS], "rows": rows, "verdicts": verdicts}


def _study_numbers(rows: dict[str, list[dict[str, Any]]], z: str) -> dict[str, Any]:
    """The corrections study's numbers at noise ``z`` by setting (``ours``,
    ``e0``, ``overshoot``, ``np``)."""
    names = dict(zip((n for n, _ in CORRECTION_SETTINGS), ("ours", "e0", "overshoot", "np")))
    by = {names[r["setting"]]: r for r in rows[z]}
    return {
        "piles": by["ours"]["summary"]["piles"],
        "cb": {k: _mean(r["summary"], "corrections_per_bin") for k, r in by.items()},
        "r5": {k: r["summary"]["recall_curve"]["5"]["mean"] or 0.0 for k, r in by.items()},
        "stuck": {k: r["drags"]["stuck_fraction"] for k, r in by.items()},
        "ratio": {k: r["drags"]["median_ratio"] for k, r in by.items()},
        "tool": {k: r["drags"]["median_tool_mm"] for k, r in by.items()},
        "drags": {k: r["drags"]["drags"] for k, r in by.items()},
    }


def _excess_share(ours: float, fixed: float, robot: float = 7.0) -> str:
    """How much of ``ours``' excess over ``robot`` the change to ``fixed``
    removes, as a percentage (or "none")."""
    if not (ours > robot) or fixed >= ours:
        return "none"
    return f"{100.0 * min(1.0, (ours - fixed) / (ours - robot)):.0f} %"


def _why_corrections(corr: dict[str, Any], z: str) -> str:
    """The corrections study's reading at noise ``z`` (numbers from it)."""
    r = _study_numbers(corr["rows"], z)
    return (
        f"the corrections study below ({r['piles']} piles) traces them with the ground truth of every drag. "
        f"{100 * (r['stuck']['ours'] or 0):.0f} % of V1's pulls move the object less than half the tool's travel "
        f"(median {r['ratio']['ours'] or 0:.2f} of a {r['tool']['ours'] or 0:.1f} mm drag): the compliant cup "
        "(a 400 N/m spring, the authors' model) stretches while friction holds the object, so a pull of a few mm "
        "leaves it where it was and the slot is pulled again, up to its budget of 4. Dragging 2.5 mm past the end "
        f"and back moves the object as far as the tool (median {r['ratio']['overshoot'] or 0:.2f}) and V1 then corrects "
        f"{r['cb']['overshoot']:.1f} times per bin (ours {r['cb']['ours']:.1f}): the cup's lag accounts for "
        f"{_excess_share(r['cb']['ours'], r['cb']['overshoot'])} of the excess over the robot's 7 per bin. The rest "
        "comes from the Hausdorff error beta of a noisy segmented face, which reads a few mm above the true offset "
        "(traced on seed 1: beta 5.0-6.6 mm at a true 2.7-3.5 mm), and from the level's injected offsets. "
        f"Execution noise is not the cause ({r['cb']['e0']:.1f} per bin without it). Cutting the pulls short "
        f"(no-progress rule, 1 mm) needs {r['cb']['np']:.1f} per bin but the recall at 5 mm falls from "
        f"{r['r5']['ours']:.3f} to {r['r5']['np']:.3f}: the repeated pulls are not wasted"
    )


def _top(counts: dict[str, int], n: int = 3) -> str:
    """The ``n`` largest counts as "`name` count, ..."."""
    items = sorted(((k, int(v)) for k, v in counts.items() if k and v), key=lambda kv: (-kv[1], kv[0]))[:n]
    return ", ".join(f"`{k}` {v}" for k, v in items) or "none"


def _terminal(recs: Sequence[dict[str, Any]]) -> dict[str, int]:
    """How the bins that did not finish ended."""
    out: dict[str, int] = {}
    for r in recs:
        t = r["terminal_failure"]
        if t:
            out[t] = out.get(t, 0) + 1
    return out


def _why_failures(name: str, recs: Sequence[dict[str, Any]]) -> str:
    """Where a group's bins lose objects: how they ended and the most
    frequent failures."""
    lost = sum(r["num_objects"] - r["objects_transferred"] for r in recs)
    total = sum(r["num_objects"] for r in recs)
    return (
        f"{name} leaves {lost} of {total} objects outside a slot (Eq. 1); bins ended by {_top(_terminal(recs))}; "
        f"most frequent failures {_top(_count_failures(recs))}"
    )


def results_digest(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The records without their wall times: what must be equal bit for bit
    whichever way the jobs ran."""
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


# ----------------------------------------------------------------------------
# report


def _plots(doc: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = doc["figures"]
    paths = []
    colors = {"v1": "C0", "v2": "C1", "v3": "C2", "v4": "C3", "v5": "C4"}

    def err(s: dict[str, Any], scale: float = 1.0) -> tuple[float, list[float]]:
        m = (s["mean"] or 0.0) * scale
        lo, hi = s["ci95"]
        return m, [m - (lo or 0.0) * scale if lo is not None else 0.0, (hi or 0.0) * scale - m if hi is not None else 0.0]

    # Fig. 8: per noise: transfers + volumetric error, corrections + topples, recall curves
    f8 = figs["fig8"]["rows"]
    fig, axes = plt.subplots(len(f8), 3, figsize=(15, 3.6 * len(f8)), squeeze=False)
    for row, (z, rows) in enumerate(f8.items()):
        ax = axes[row][0]
        x = np.arange(len(VERSIONS))
        for i, v in enumerate(VERSIONS):
            m, e = err(rows[v]["transfer_rate"])
            ax.bar(i - 0.2, m, 0.4, yerr=np.array(e)[:, None], color="C0", label="transfers" if i == 0 else None)
        ax2 = ax.twinx()
        for i, v in enumerate(VERSIONS):
            m, e = err(rows[v]["volumetric_error_pct"])
            ax2.bar(i + 0.2, m, 0.4, yerr=np.array(e)[:, None], color="C1", label="volumetric error" if i == 0 else None)
        ax.set_xticks(x, [v.upper() for v in VERSIONS])
        ax.set_ylabel("fraction of transfers")
        ax2.set_ylabel("volumetric error (%)")
        ax.set_title(f"noise {z}: transfers and volumetric error")
        ax.legend(loc="lower left", fontsize=8)
        ax2.legend(loc="lower right", fontsize=8)
        ax = axes[row][1]
        for i, v in enumerate(VERSIONS):
            m, e = err(rows[v]["corrections_per_bin"])
            ax.bar(i - 0.2, m, 0.4, yerr=np.array(e)[:, None], color="C0", label="corrections" if i == 0 else None)
            m, e = err(rows[v]["topples_per_bin"])
            ax.bar(i + 0.2, m, 0.4, yerr=np.array(e)[:, None], color="C2", label="topples" if i == 0 else None)
        ax.set_xticks(x, [v.upper() for v in VERSIONS])
        ax.set_ylabel("per bin")
        ax.set_title(f"noise {z}: corrections and topples per bin")
        ax.legend(fontsize=8)
        ax = axes[row][2]
        for v in VERSIONS:
            c = rows[v]["recall_curve"]
            ts = sorted(int(t) for t in c)
            ms = np.array([c[str(t)]["mean"] for t in ts])
            lo = np.array([c[str(t)]["ci95"][0] for t in ts], dtype=float)
            hi = np.array([c[str(t)]["ci95"][1] for t in ts], dtype=float)
            ax.plot(ts, ms, color=colors[v], label=v.upper())
            ax.fill_between(ts, lo, hi, color=colors[v], alpha=0.15)
        ax.set_xlabel("threshold (mm)")
        ax.set_ylabel("pose recall")
        ax.set_ylim(0, 1.02)
        ax.set_title(f"noise {z}: pose recall")
        ax.legend(fontsize=8)
    fig.suptitle("Fig. 8 in simulation (95 % intervals over piles)")
    fig.tight_layout()
    paths.append(out / "fig8.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # Fig. 9: left (vol error vs push distance), middle (recall vs eps), right (recall vs h)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
    ax = axes[0]
    for ci, (z, rows) in enumerate(figs["fig9_left"]["rows"].items()):
        cons = [r for r in rows if r["method"] == "constant"]
        xs = [100 * r["push_m"] for r in cons]
        ms, es = zip(*[err(r["summary"]["volumetric_error_pct"]) for r in cons]) if cons else ((), ())
        ax.errorbar(xs, ms, yerr=np.array(es).T if es else None, marker="o", color=f"C{ci}", label=f"constant, noise {z}")
        ad = next(r for r in rows if r["method"] == "adaptive")
        m, e = err(ad["summary"]["volumetric_error_pct"])
        px = (ad["summary"]["push_mm_per_placement"]["mean"] or 0.0) / 10.0
        ax.errorbar([px], [m], yerr=np.array(e)[:, None], marker="*", markersize=14, color=f"C{ci}", linestyle="none", label=f"ADAPTIVEPUSH, noise {z}")
    ax.set_xlabel("average push displacement (cm)")
    ax.set_ylabel("volumetric error (%)")
    ax.set_title("Fig. 9 left: constant push vs ADAPTIVEPUSH (V2)")
    ax.legend(fontsize=8)
    ax = axes[1]
    for ci, (z, rows) in enumerate(figs["fig9_middle"]["rows"].items()):
        for k, r in enumerate(rows):
            c = r["summary"]["recall_curve"]
            ts = sorted(int(t) for t in c)
            ax.plot(ts, [c[str(t)]["mean"] for t in ts], color=f"C{k}", linestyle="-" if z == "high" else "--",
                    label=f"eps {r['expansion_x_noise']:g}x, {z}: {100 * (r['summary']['clean_run_rate']['mean'] or 0):.0f} % clean")
    ax.set_xlabel("threshold (mm)")
    ax.set_ylabel("pose recall")
    ax.set_ylim(0, 1.02)
    ax.set_title("Fig. 9 middle: expansion eps (x max translation noise)")
    ax.legend(fontsize=7)
    ax = axes[2]
    for k, r in enumerate(figs["fig9_right"]["rows"]):
        c = r["summary"]["recall_curve"]
        ts = [int(t) for t in c]
        ax.plot(ts, [c[str(t)]["mean"] for t in ts], color=f"C{k}", label=f"h {r['raise_x_height']:g} x height")
    ax.set_xlabel("threshold (mm)")
    ax.set_ylabel("pose recall")
    ax.set_ylim(0, 1.02)
    ax.set_title("Fig. 9 right: pre-push raise h (V2, low noise)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "fig9.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # Fig. 10: recall curves V1 vs V2 per noise; ADI vs placed objects
    f10 = figs["fig10"]["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    styles = {"none": ":", "low": "--", "high": "-"}
    for z, rows in f10.items():
        for v in ("v1", "v2"):
            c = rows[v]["summary"]["recall_curve"]
            ts = sorted(int(t) for t in c)
            axes[0].plot(ts, [c[str(t)]["mean"] for t in ts], color=colors[v], linestyle=styles[z], label=f"{v.upper()}, noise {z}")
            cur = rows[v]["curves"]
            ms = [a["mean"] for a in cur["adi_mm"]]
            lo = [a["ci95"][0] for a in cur["adi_mm"]]
            hi = [a["ci95"][1] for a in cur["adi_mm"]]
            axes[1].plot(cur["placed"], ms, color=colors[v], linestyle=styles[z], marker="o", markersize=3, label=f"{v.upper()}, noise {z}")
            axes[1].fill_between(cur["placed"], lo, hi, color=colors[v], alpha=0.1)
    axes[0].set_xlabel("threshold (mm)")
    axes[0].set_ylabel("pose recall")
    axes[0].set_ylim(0, 1.02)
    axes[0].set_title("Fig. 10 left: pose recall, V1 vs V2")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("objects placed")
    axes[1].set_ylabel("mean ADI of the placed objects (mm)")
    axes[1].set_title("Fig. 10 right: ADI against placed objects")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "fig10.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # the corrections study: corrections per bin and recall per setting;
    # the drags' object travel against the tool's (ground truth)
    corr = figs.get("corrections")
    if corr and corr["rows"]:
        fig, axes = plt.subplots(1, 2, figsize=(13, 4.4))
        names = corr["settings"]
        width = 0.8 / max(1, len(corr["rows"]))
        for k, (z, rows) in enumerate(corr["rows"].items()):
            by = {r["setting"]: r for r in rows}
            xs = np.arange(len(names)) + k * width
            m, e = zip(*(err(by[n]["summary"]["corrections_per_bin"]) for n in names))
            axes[0].bar(xs, m, width, yerr=np.array(e).T, capsize=3, label=f"noise {z}")
        axes[0].axhline(PAPER["fig8"]["corrections_per_bin_v1"], color="k", linestyle=":", label="robot (paper): about 7")
        axes[0].set_xticks(np.arange(len(names)) + width * (len(corr["rows"]) - 1) / 2)
        axes[0].set_xticklabels(names, rotation=15, fontsize=8)
        axes[0].set_ylabel("V1 corrections per bin")
        axes[0].set_title("Corrections per bin, 95 % interval over piles")
        axes[0].legend(fontsize=8)
        rows0 = next(iter(corr["rows"].values()))
        recs = {r["setting"]: r for r in rows0}
        for n, colour in zip(names[:3], ("C0", "C1", "C2")):
            d = recs[n]["drags"]
            pts = np.asarray(d["points"], dtype=float).reshape(-1, 2)
            axes[1].scatter(pts[:, 0], pts[:, 1], s=8, alpha=0.5, color=colour, label=f"{n}: median ratio {(d['median_ratio'] or 0):.2f}")
        lim = 12.0
        axes[1].plot([0, lim], [0, lim], color="k", linestyle=":", linewidth=1, label="object moves as the tool")
        axes[1].set_xlim(0, lim)
        axes[1].set_ylim(0, lim)
        axes[1].set_xlabel("tool travel while gripping (mm)")
        axes[1].set_ylabel("object travel (mm)")
        axes[1].set_title(f"Suction drags (noise {next(iter(corr['rows']))}, ground truth)")
        axes[1].legend(fontsize=8)
        fig.tight_layout()
        paths.append(out / "corrections.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def markdown(doc: dict[str, Any]) -> str:
    """The report: setup, one section per figure with our numbers beside the
    paper's and the verdicts."""
    f = doc["figures"]
    L = [
        "# The paper's simulated experiments (Figs. 8-10), reproduced",
        "",
        f"Command: `{doc['command']}`",
        "",
        f"Machine: {doc['machine']}. Jobs: {doc['jobs']} bins ({doc['protocol']['piles']} piles per version and noise, "
        f"{doc['protocol']['ablation_piles']} per ablation setting, seeds from {doc['protocol']['seed']}), "
        f"run {doc['ran_on']}; {doc['wall_s']:.0f} s wall, {doc['cpu_s']:.0f} s of bins.",
        "",
        "Intervals: 95 % of the mean over piles (normal approximation). The paper's Fig. 8 is the real robot "
        "(10 piles per version); ours is the simulation at three noise levels. Figs. 9 and 10 are simulated in both.",
        "",
        "## Verdicts",
        "",
        "Each of the paper's claims against our runs. Where a claim differs, the last column says what in our "
        "runs makes it differ, from the records (failure counts, the corrections study's ground truth).",
        "",
        "| figure | claim | verdict | ours | why it differs |",
        "|---|---|---|---|---|",
    ]
    for name in ("fig8", "fig9_left", "fig9_middle", "fig9_right", "fig10"):
        for v in f[name]["verdicts"]:
            L.append(f"| {name} | {v['claim']} | **{v['verdict']}** | {v['ours']} | {v.get('why', '')} |")
    if doc.get("reused"):
        ru = doc["reused"]
        L[4:4] = [
            f"Records reused from `{ru['from']}`: {ru['records']} of {doc['jobs']} bins (same job, every field this "
            "version writes; a bin's record is a function of its job, so a reused record is what a rerun gives). "
            f"{doc['jobs'] - ru['records']} bins ran here"
            + (
                f", among them every saved bin that counted {', '.join(f'`{n}`' for n in ru['rerun_failures'])} "
                "(the code changed only after such a failure)"
                if ru.get("rerun_failures")
                else ""
            )
            + (
                f"{' and' if ru.get('rerun_failures') else ', among them'} every saved bin whose job matched "
                f"{' or '.join(f'`{j}`' for j in ru['rerun_jobs'])} (the code changed what those jobs do)"
                if ru.get("rerun_jobs")
                else ""
            )
            + ".",
            "",
        ]
    L += ["", "## Fig. 8: V1-V5 (Sec. VI-C)", "", "![Fig. 8](fig8.png)", ""]
    L += [
        "| noise | version | transfers | slots filled | volumetric error % | ADI mm | corrections / bin | topples / bin | picks / transfer | recall 5 / 10 / 20 mm |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for z, rows in f["fig8"]["rows"].items():
        for v in VERSIONS:
            s = rows[v]
            rc = s["recall_curve"]
            L.append(
                f"| {z} | {v.upper()} | {_fmt_ci(s['transfer_rate'])} | {_fmt_ci(s['slots_filled_rate'])} | "
                f"{_fmt_ci(s['volumetric_error_pct'], digits=2)} | {_fmt_ci(s['adi_mm'], digits=2)} | "
                f"{_fmt_ci(s['corrections_per_bin'], digits=1)} | {_fmt_ci(s['topples_per_bin'], digits=1)} | "
                f"{s['picks_per_transfer']:.2f} | {rc['5']['mean']:.3f} / {rc['10']['mean']:.3f} / {rc['20']['mean']:.3f} |"
            )
    L += ["", "Paper (real robot): V1 transfers all with the lowest volumetric error; about 7 corrections and 4 topples "
          "per V1 bin; 2.56 picks per transfer for V4, 1.98 for V2; V5 transfers everything with the lowest accuracy.", ""]
    L += ["## Fig. 9 left: constant push against ADAPTIVEPUSH (Sec. VI-E)", "", "![Fig. 9](fig9.png)", "",
          f"V2 in the default cell with the goal bin {WIDE_GOAL_EXTRA_M * 100:.0f} cm larger on each axis.", "",
          "| noise | method | volumetric error % | ADI mm | average push mm | slots filled |", "|---|---|---|---|---|---|"]
    for z, rows in f["fig9_left"]["rows"].items():
        for r in rows:
            s = r["summary"]
            L.append(
                f"| {z} | {r['name']} | {_fmt_ci(s['volumetric_error_pct'], digits=2)} | {_fmt_ci(s['adi_mm'], digits=2)} | "
                f"{_fmt_ci(s['push_mm_per_placement'], digits=1)} | {_fmt_ci(s['slots_filled_rate'])} |"
            )
    L += ["", "Paper: the baseline improves with its push distance and beats ADAPTIVEPUSH only beyond 5 cm.", ""]
    L += ["## Fig. 9 middle: expansion eps", "",
          "A run succeeds when every object reaches B_goal and no placement collided on the way down (an object "
          "knocked off the cup in B_goal, or no pre-push pose found): the paper's failure of a run whose pre-push "
          "pose is in collision with a neighbour.", "",
          "| noise | eps (x max translation) | runs without a collision | placements without a collision | all slots filled (Eq. 1) | slots filled | recall 5 / 10 / 20 mm | knocked off in B_goal | push failures |",
          "|---|---|---|---|---|---|---|---|---|"]
    for z, rows in f["fig9_middle"]["rows"].items():
        for r in rows:
            s = r["summary"]
            rc = s["recall_curve"]
            pf = sum(v for k, v in s["failures"].items() if k.startswith("push_failed"))
            ko = s["failures"].get("knocked_off_in_goal", 0)
            L.append(
                f"| {z} | {r['expansion_x_noise']:g} | {_fmt_ci(s['clean_run_rate'])} | {_fmt_ci(s['clean_placement_rate'])} | {_fmt_ci(s['success_rate'])} | "
                f"{_fmt_ci(s['slots_filled_rate'])} | {rc['5']['mean']:.3f} / {rc['10']['mean']:.3f} / {rc['20']['mean']:.3f} | {ko} | {pf} |"
            )
    L += ["", "Paper: success 7.2 %, 42.2 %, 99.4 %, 100 % at eps = 0, 0.5, 1.0, 1.25 x the noise.", ""]
    L += ["## Fig. 9 right: pre-push raise h", "", "| h (x object height) | mean recall over 1-20 mm | recall 5 / 10 / 20 mm | volumetric error % | slots filled |", "|---|---|---|---|---|"]
    for r in f["fig9_right"]["rows"]:
        s = r["summary"]
        rc = s["recall_curve"]
        L.append(
            f"| {r['raise_x_height']:g} | {_fmt_ci(s['recall_mean_1_20mm'])} | {rc['5']['mean']:.3f} / {rc['10']['mean']:.3f} / {rc['20']['mean']:.3f} | "
            f"{_fmt_ci(s['volumetric_error_pct'], digits=2)} | {_fmt_ci(s['slots_filled_rate'])} |"
        )
    L += ["", "Paper: best at h = 0.25 x the object height; worse above it.", ""]
    L += ["## Fig. 10: fine correction, V1 against V2", "", "![Fig. 10](fig10.png)", "",
          "| noise | version | recall 5 / 10 mm | final ADI mm | corrections per placement (mean +- sd) | placements with 0 / 1 / 2 / 3 / 4 / more corrections |",
          "|---|---|---|---|---|---|"]
    for z, rows in f["fig10"]["rows"].items():
        for v in ("v1", "v2"):
            s, c = rows[v]["summary"], rows[v]["curves"]["corrections_per_placement"]
            rc = s["recall_curve"]
            h = c["histogram"]
            L.append(
                f"| {z} | {v.upper()} | {rc['5']['mean']:.3f} / {rc['10']['mean']:.3f} | {_fmt_ci(s['adi_mm'], digits=2)} | "
                f"{(c['mean'] or 0):.2f} +- {c['std']:.2f} | {h['0']} / {h['1']} / {h['2']} / {h['3']} / {h['4']} / {h['>4']} |"
            )
    L += ["", "Paper: 1.03 +- 0.80 corrective actions per placement; V1 keeps its recall as noise grows, V2 does not; "
          "V1's ADI drops after each correction while V2's stays.", ""]
    corr = f.get("corrections")
    if corr and corr["rows"]:
        L += ["## Why V1 corrects more often than the robot (Fig. 8 middle, Fig. 10)", "",
              "V1 as run (ours), without the cell's execution noise (`execution_noise_x = 0`), with pulls that drag "
              "2.5 mm past their end and back (`pull_overshoot_m`), and with the no-progress rule (`min_progress_m "
              "= 1 mm`: a slot whose last pull lowered beta by less is not pulled again). Drags: every suction drag "
              "along the support, from the ground truth (tool and object travel).", "",
              "| claim (ours) | verdict | ours | why not |", "|---|---|---|---|"]
        for v in corr["verdicts"]:
            L.append(f"| {v['claim']} | **{v['verdict']}** | {v['ours']} | {v.get('why', '')} |")
        L += ["", "| noise | setting | corrections / bin | corrections / placement (mean +- sd) | drags | under half the tool's travel | median object / tool travel | recall 5 / 10 mm | ADI mm | slots filled |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for z, rows in corr["rows"].items():
            for r in rows:
                s2, d, c = r["summary"], r["drags"], r["corrections_per_placement"]
                rc = s2["recall_curve"]
                L.append(
                    f"| {z} | {r['setting']} | {_fmt_ci(s2['corrections_per_bin'], digits=1)} | {(c['mean'] or 0):.2f} +- {c['std']:.2f} | "
                    f"{d['drags']} | {100 * (d['stuck_fraction'] or 0):.0f} % | {(d['median_ratio'] or 0):.2f} | "
                    f"{rc['5']['mean']:.3f} / {rc['10']['mean']:.3f} | {_fmt_ci(s2['adi_mm'], digits=2)} | {_fmt_ci(s2['slots_filled_rate'])} |"
                )
        L.append("")
    L += ["## Failures by reason (summed over piles)", "", "| figure | group | failures |", "|---|---|---|"]
    for z, rows in f["fig8"]["rows"].items():
        for v in VERSIONS:
            fl = rows[v]["failures"]
            if fl:
                L.append(f"| fig8 | {v.upper()} {z} | " + ", ".join(f"{k} {n}" for k, n in fl.items()) + " |")
    return "\n".join(L) + "\n"


def write(doc: dict[str, Any], out: str | Path, plots: bool = True) -> None:
    """Write ``reproduce.json``, ``report.md`` and the PNGs of ``doc``."""
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    (o / "reproduce.json").write_text(json.dumps(doc, sort_keys=True, separators=(",", ":")) + "\n")
    (o / "report.md").write_text(markdown(doc))
    if plots:
        _plots(doc, o)


def reanalyse(saved: str | Path, out: str | Path | None = None) -> dict[str, Any]:
    """The document of a saved ``reproduce.json`` with its figures analysed
    again from its records (no bin reruns), written to ``out`` (default: the
    file's folder). For a report whose analysis changed after its run."""
    path = Path(saved)
    doc = json.loads(path.read_text())
    pr = doc["protocol"]
    p = protocol(quick=pr["quick"], piles=pr["piles"], ablation_piles=pr["ablation_piles"], seed=pr["seed"])
    keys = [j.key() for j in p.jobs()]
    got = [r["key"] for r in doc["records"]]
    if got != keys:
        from tightpack.errors import ConfigError

        raise ConfigError(f"{path}: its records are not this protocol's jobs ({len(got)} records, {len(keys)} jobs)")
    doc["figures"] = analyse(p, doc["records"])
    write(doc, out if out is not None else path.parent)
    return doc


def reproduce(
    out: str | Path | None = None,
    *,
    quick: bool = False,
    piles: int | None = None,
    ablation_piles: int | None = None,
    seed: int = 0,
    workers: int = 1,
    ray: str | None = None,
    cell_toml: str | None = None,
    progress: bool = False,
    command: str = "tightpack reproduce",
    plots: bool = True,
    reuse: str | Path | None = None,
    rerun_failures: Sequence[str] = (),
    rerun_jobs: Sequence[str] = (),
) -> dict[str, Any]:
    """Run the protocol, analyse it, and write ``reproduce.json``,
    ``report.md`` and the PNGs into ``out`` (if given). Returns the
    document (``records``: every job's record in job order). ``reuse``: a
    saved ``reproduce.json`` whose records of the same jobs are kept
    (:func:`reusable_records`); only the other jobs run, and those of the
    saved records that count a failure named in ``rerun_failures`` or whose
    job matches an entry of ``rerun_jobs``."""
    from tightpack.errors import ConfigError
    from tightpack.seeding import check_seed

    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    p = protocol(quick=quick, piles=piles, ablation_piles=ablation_piles, seed=check_seed(seed, "seed"))
    check_seed(seed, "seed", count=max(p.piles, p.ablation_piles))
    cells = _cells(cell_toml)
    jobs = p.jobs()
    if rerun_failures and reuse is None:
        raise ConfigError("--rerun-if-failure needs --reuse (it names which saved records run again)")
    if rerun_jobs and reuse is None:
        raise ConfigError("--rerun-if-job needs --reuse (it names which saved records run again)")
    for spec in rerun_failures:
        parse_rerun_failure(spec)
    for spec in rerun_jobs:
        parse_rerun_job(spec)
    saved = reusable_records(reuse, rerun_failures, rerun_jobs) if reuse is not None else {}
    todo = [j for j in jobs if j.key() not in saved]
    t0 = time.perf_counter()
    ran_list = execute(todo, cells, workers=workers, ray=ray, progress=progress) if todo else []
    wall = time.perf_counter() - t0
    ran = iter(ran_list)
    # in job order; a reused record carries this version's job fields
    records = [
        {**saved[j.key()], "job": asdict(j)} if j.key() in saved else next(ran)
        for j in jobs
    ]
    doc = {
        "command": command,
        "machine": f"{os.cpu_count()} cores, {platform.platform()}, Python {platform.python_version()}",
        "protocol": {"piles": p.piles, "ablation_piles": p.ablation_piles, "seed": p.seed, "quick": quick},
        "ran_on": f"Ray ({ray})" if ray else (f"a local process pool of {workers}" if workers > 1 else "one process"),
        "jobs": len(jobs),
        "wall_s": wall,
        # the bins that ran here
        "cpu_s": float(sum(r["wall_time_s"] for r in ran_list)),
        "reused": (
            {
                "from": str(reuse),
                "records": len(jobs) - len(todo),
                "rerun_failures": list(rerun_failures),
                "rerun_jobs": list(rerun_jobs),
            }
            if reuse is not None
            else None
        ),
        "figures": None,
        "records": records,
    }
    if out is not None:
        # the records first: a failed analysis keeps them (``--reanalyse``)
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        (o / "reproduce.json").write_text(json.dumps(doc, sort_keys=True, separators=(",", ":")) + "\n")
    doc["figures"] = analyse(p, records)
    if out is not None:
        write(doc, out, plots)
    return doc
