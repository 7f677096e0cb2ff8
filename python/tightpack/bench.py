"""``tightpack bench``: every performance figure of issue 5 in one run.

Sections of the report (a dict, written as JSON and as a markdown table):

``soapbin``
    The soap-bin reference scene (``shared/scenes/soap-bin.md``) on our
    engine: S, A, B, C, D with the specification's key names, sleeping off at
    the top level and on under ``sleeping_on``; ``C.640x480.noisy_fps`` is the
    depth frame rate with the SR300 noise model on. Medians of 7 repetitions
    (2 with ``quick``) after a warm-up, with ``_min`` / ``_max``.
``vector_env``
    Env-steps/s of :class:`tightpack.envs.TightpackVectorEnv` against the raw
    Rust batch (``_core.bench_raw``: the same batch, seeds and mid-range
    actions, Rust-owned buffers) for every id at N = 1, 16, 64 with 1 and 2
    threads; ``python_overhead`` is ``rust / python - 1``. Ids whose step is a
    whole primitive (PackPlace, PackPrimitive, PackResidual: a pick, carry
    and placement each) run ``event_steps`` steps per repetition.
``vector_env_episodes``
    The primitive-level ids over whole episodes (issue 13's measure): the
    scripted action, autoresets, N = 16 with 1 and 2 threads on the default
    9-bar task (2 bars on the 320x240 cell, N = 2, with ``quick``).
``v1_bin``
    Wall time of one full V1 bin (9 soap bars, ``low`` noise, one thread) on
    the default cell: median, min and max over ``v1_episodes`` seeded bins.
``memory``
    Resident memory per env: the RSS growth from N = 1 to N = 16 envs
    (measured in a fresh subprocess per id), divided by 15, after the reset
    and after one step (what the first step allocates and keeps), and the
    peak RSS (the transient full-resolution captures of the scripted
    primitives count there).
``peers`` (with ``peers=True``)
    The same scene in PyBullet and MuJoCo (:mod:`tightpack.peers`, the
    ``.[peers]`` extra) in the same run, their agreement checks, and the
    ratios ours/peer.
``targets``
    Issue 5's targets, each with the measured value and ``met`` / ``not met``
    / ``n/a`` (a figure that needs the peers and was run without them).

Speed figures depend on the machine and its load; the report records the
core count, the load average before and after, and the cargo profile of the
extension (``pip install .`` builds release; ``maturin develop`` debug).
Only ratios measured side by side in one run mean anything.

Example::

    >>> from tightpack.bench import run, markdown
    >>> report = run(quick=True)            # doctest: +SKIP
    >>> print(markdown(report))             # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from tightpack import _core
from tightpack.envs import ENV_IDS, TightpackVectorEnv

__all__ = ["bench", "episodes_bench", "fast_cell_path", "soapbin", "v1_bin", "memory_per_env", "run", "markdown", "TARGETS"]



def fast_cell_path() -> str:
    """Path of a file holding ``config/cell-fast.toml`` (the default cell
    with the cameras at 320x240: perception on a quarter of the pixels);
    ``quick`` runs the primitive-level ids on it. Written to the temporary
    directory from the copy built into the extension."""
    path = Path(tempfile.gettempdir()) / f"tightpack-cell-fast-{os.getuid() if hasattr(os, 'getuid') else 0}.toml"
    text = _core.builtin_cell_toml("fast")
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return str(path)


def _stats(samples: Sequence[float]) -> dict[str, float]:
    return {"median": float(statistics.median(samples)), "min": float(min(samples)), "max": float(max(samples))}


def _is_event(env_id: str) -> bool:
    return float(_core.env_spec(env_id, "{}")["step_period_s"]) == 0.0


def bench(
    env_ids: Sequence[str] | None = None,
    sizes: Sequence[int] = (1, 16, 64),
    steps: int = 50,
    threads: Sequence[int] = (1, 2),
    env_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
    event_steps: int = 2,
    reps: int = 3,
    event_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Vector-env and raw-batch steps/s for every id, batch size and thread
    count (0 = one thread per core): ``reps`` timed repetitions after a
    warm-up step, median with min and max. ``event_kwargs`` are extra env
    options for the primitive-level ids (merged over ``env_kwargs``)."""
    env_kwargs = dict(env_kwargs or {})
    results = []
    for env_id in env_ids or ENV_IDS:
        event = _is_event(env_id)
        kw = dict(env_kwargs, **(event_kwargs or {})) if event else dict(env_kwargs)
        k = int(event_steps if event else steps)
        for num_threads in threads:
            for n in sizes:
                if progress:
                    progress(f"vector env {env_id} N={n} threads={num_threads}")
                venv = TightpackVectorEnv(env_id, num_envs=int(n), num_threads=int(num_threads), **kw)
                venv.reset(seed=seed)
                mid = ((venv.single_action_space.low + venv.single_action_space.high) / 2).astype(np.float32)
                actions = np.tile(mid, (int(n), 1))
                venv.step(actions)  # warm-up
                py, rust = [], []
                for _ in range(max(1, reps)):
                    t0 = time.perf_counter()
                    for _ in range(k):
                        venv.step(actions)
                    py.append(n * k / (time.perf_counter() - t0))
                    rust.append(_core.bench_raw(env_id, int(n), k, int(num_threads), json.dumps(kw), seed))
                venv.close()
                p, r = _stats(py), _stats(rust)
                results.append(
                    {
                        "env_id": env_id,
                        "num_envs": int(n),
                        "threads": int(num_threads) or (os.cpu_count() or 1),
                        "steps": k,
                        "reps": max(1, reps),
                        "python_steps_per_s": p["median"],
                        "python_steps_per_s_min": p["min"],
                        "python_steps_per_s_max": p["max"],
                        "rust_steps_per_s": r["median"],
                        "rust_steps_per_s_min": r["min"],
                        "rust_steps_per_s_max": r["max"],
                        "python_overhead": max(0.0, r["median"] / p["median"] - 1.0),
                    }
                )
    return {"cpu_count": os.cpu_count(), "env_kwargs": env_kwargs, "event_kwargs": event_kwargs or {}, "results": results}


def episodes_bench(
    env_ids: Sequence[str],
    num_envs: int = 16,
    threads: Sequence[int] = (1, 2),
    episodes: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Env-steps/s of the primitive-level ids over whole episodes (issue 13):
    a vector env of ``num_envs`` under the id's scripted action (the Rust
    ``baseline_actions``, so the episodes are the task being solved, not
    mid-range actions stopping early), same-step autoreset, stepped until
    ``episodes`` episodes (default ``num_envs``) have ended; every step of
    the run counts, the first of each episode and the resets included."""
    results = []
    kw = dict(env_kwargs or {})
    for env_id in env_ids:
        for num_threads in threads:
            if progress:
                progress(f"whole episodes {env_id} N={num_envs} threads={num_threads}")
            venv = TightpackVectorEnv(env_id, num_envs=int(num_envs), num_threads=int(num_threads), **kw)
            venv.reset(seed=seed)
            want = int(episodes or num_envs)
            done, steps, lengths = 0, 0, []
            cur = np.zeros(int(num_envs), dtype=np.int64)
            t0 = time.perf_counter()
            while done < want:
                a = venv._core.batch.baseline_actions()
                _, _, term, trunc, _ = venv.step(a)
                steps += int(num_envs)
                cur += 1
                for i in np.flatnonzero(term | trunc):
                    lengths.append(int(cur[i]))
                    cur[i] = 0
                    done += 1
            wall = time.perf_counter() - t0
            venv.close()
            results.append(
                {
                    "env_id": env_id,
                    "num_envs": int(num_envs),
                    "threads": int(num_threads) or (os.cpu_count() or 1),
                    "episodes": done,
                    "steps": steps,
                    "mean_episode_length": float(np.mean(lengths)),
                    "wall_s": wall,
                    "python_steps_per_s": steps / wall,
                }
            )
    return {"env_kwargs": kw, "policy": "scripted-v1", "results": results}


def soapbin(quick: bool = False) -> dict[str, Any]:
    """Our soap-bin figures (the ``soapbin`` binary's JSON)."""
    return json.loads(_core.bench_soapbin(quick))


def v1_bin(episodes: int = 3, seed: int = 0, noise: str = "low", cell: str | None = None) -> dict[str, Any]:
    """Wall time of full V1 bins on one thread: ``episodes`` seeded bins of
    the default scenario (9 soap bars), median / min / max seconds per bin,
    with the bins' packing result (so a fast but failing run shows)."""
    cell_toml = Path(cell).read_text() if cell else None
    report_json, _ = _core.evaluate_scripted("v1", noise, int(episodes), int(seed), 1, cell_toml, None, None, True)
    rep = json.loads(report_json)
    walls = [float(e["wall_time_s"]) for e in rep["per_episode"]]
    s = _stats(walls)
    return {
        "episodes": int(episodes),
        "seed": int(seed),
        "noise": noise,
        "threads": 1,
        "cell": cell or "default",
        "wall_s_per_bin": s["median"],
        "wall_s_per_bin_min": s["min"],
        "wall_s_per_bin_max": s["max"],
        "robot_time_s_per_bin": rep["robot_time_s_per_bin"],
        "slots_filled_rate": rep["slots_filled_rate"],
        "volumetric_error_pct": rep["volumetric_error_pct"],
    }


_MEMORY_PROBE = r"""
import json, sys
import numpy as np
from tightpack.envs import TightpackVectorEnv
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * __import__("os").sysconf("SC_PAGE_SIZE")
env_id, n, kw = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
before = rss()
venv = TightpackVectorEnv(env_id, num_envs=n, num_threads=1, **kw)
venv.reset(seed=0)
after_reset = rss()
mid = (venv.single_action_space.low + venv.single_action_space.high) / 2
venv.step(np.tile(mid.astype(np.float32), (n, 1)))
# VmHWM: this process's own high-water mark (ru_maxrss would carry the
# parent's peak across exec on Linux)
with open("/proc/self/status") as f:
    hwm = next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmHWM:"))
print(json.dumps({"rss_before": before, "rss_after": after_reset, "rss_after_step": rss(), "peak_rss": hwm}))
"""


def memory_per_env(env_id: str, n: int = 16, env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Resident memory per env of ``env_id``: RSS after creating and
    resetting N envs minus RSS with one env, over ``n - 1`` (each in a fresh
    interpreter, so nothing cached from other ids counts). Linux only
    (``/proc``); elsewhere ``None``."""
    if not os.path.exists("/proc/self/statm"):
        return {"env_id": env_id, "bytes_per_env": None, "reason": "needs /proc (Linux)"}
    kw = json.dumps(env_kwargs or {})
    got = []
    for k in (1, n):
        out = subprocess.run(
            [sys.executable, "-c", _MEMORY_PROBE, env_id, str(k), kw], capture_output=True, text=True, check=True
        )
        got.append(json.loads(out.stdout.strip().splitlines()[-1]))
    per = (got[1]["rss_after"] - got[0]["rss_after"]) / (n - 1)
    per_step = (got[1]["rss_after_step"] - got[0]["rss_after_step"]) / (n - 1)
    return {
        "env_id": env_id,
        "num_envs": [1, n],
        "rss_bytes": [got[0]["rss_after"], got[1]["rss_after"]],
        "bytes_per_env": per,
        "mib_per_env": per / 2**20,
        # after one step: buffers the first step allocates and keeps
        "mib_per_env_after_step": per_step / 2**20,
        "peak_rss_mib": [got[0]["peak_rss"] / 2**20, got[1]["peak_rss"] / 2**20],
    }


#: Issue 5's targets: (name, how it is computed, threshold).
TARGETS = [
    ("A physics steps/s, one world, sleeping off", "ours A / MuJoCo A", 2.0),
    ("D steps/s during the contact-rich push", "ours D / MuJoCo D", 2.0),
    ("B world-steps/s, 16 worlds, 2 threads vs 1 thread", "ours B.2thread / B.1thread", 1.8),
    ("C depth fps at 64x64 and 320x240 vs MuJoCo mj_multiRay", "min over both sizes of ours / MuJoCo", 10.0),
    ("C depth fps at 64x64 and 320x240 vs PyBullet TinyRenderer", "min over both sizes of ours / PyBullet", 10.0),
    ("wall time per full V1 bin, one thread", "median seconds (at most)", 1.0),
    ("Python overhead of the vector env at N = 16", "max over thread counts, PackMotion-v0 (at most)", 0.05),
    (
        "primitive-level ids, whole episodes, N = 16, 2 threads (issue 13)",
        "min over PackPlace, PackPrimitive, PackResidual of env-steps/s",
        100.0,
    ),
    (
        "primitive-level ids, whole episodes, N = 16, 1 thread (issue 13)",
        "min over PackPlace, PackPrimitive, PackResidual of env-steps/s",
        50.0,
    ),
]


def _targets(report: dict[str, Any]) -> list[dict[str, Any]]:
    ours = report.get("soapbin", {})
    peers = {k: v for k, v in report.get("peers", {}).get("engines", {}).items() if "error" not in v}
    mj, pb = peers.get("mujoco"), peers.get("pybullet")

    def ratio(key: str, peer: dict | None, peer_key: str | None = None) -> float | None:
        if peer is None or key not in ours or (peer_key or key) not in peer or not peer[peer_key or key]:
            return None
        return ours[key] / peer[peer_key or key]

    def c_ratio(peer: dict | None, method: str) -> float | None:
        r = [ratio(f"C.{s}.fast_fps", peer, f"C.{s}.{method}_fps") for s in ("64x64", "320x240")]
        return None if any(x is None for x in r) else min(r)  # type: ignore[type-var]

    b = None
    if ours.get("B.1thread_world_steps_per_s"):
        b = ours["B.2thread_world_steps_per_s"] / ours["B.1thread_world_steps_per_s"]
    v1 = report.get("v1_bin", {}).get("wall_s_per_bin")
    over = [
        r["python_overhead"]
        for r in report.get("vector_env", {}).get("results", [])
        if r["env_id"] == "tightpack/PackMotion-v0" and r["num_envs"] == 16
    ]
    def whole(threads: int) -> float | None:
        rows = [
            r["python_steps_per_s"]
            for r in report.get("vector_env_episodes", {}).get("results", [])
            if r["num_envs"] == 16 and r["threads"] == threads
        ]
        return min(rows) if len(rows) == 3 else None

    values = [
        ratio("A.steps_per_s", mj),
        ratio("D.steps_per_s", mj),
        b,
        c_ratio(mj, "mj_multiray"),
        c_ratio(pb, "tinyrenderer"),
        v1,
        max(over) if over else None,
        None if report.get("quick") else whole(2),
        None if report.get("quick") else whole(1),
    ]
    out = []
    for (name, how, thr), v in zip(TARGETS, values):
        at_most = "at most" in how
        verdict = "n/a" if v is None else ("met" if (v <= thr if at_most else v >= thr) else "not met")
        needs_peers = "MuJoCo" in how or "PyBullet" in how or "MuJoCo" in name or "PyBullet" in name
        out.append(
            {
                "target": name,
                "measure": how,
                "threshold": thr,
                "value": v,
                "verdict": verdict,
                "needs_peers": needs_peers,
                # measured on the 9-bar task at N = 16: not in a quick run
                "needs_full_run": "whole episodes" in name,
            }
        )
    return out


def run(
    quick: bool = False,
    peers: bool = False,
    env_ids: Sequence[str] | None = None,
    v1_episodes: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every section (see the module docs) in one run. ``quick`` (for CI, no
    thresholds asserted): 2 soap-bin repetitions, N = 1 and 16 on one and two
    threads, the primitive-level ids at N = 1 only on the 320x240 cell with 2
    bars (and two whole 2-bar episodes each), one V1 bin, memory of one id;
    well under a minute in a release build."""
    say = progress or (lambda _m: None)
    t_start = time.perf_counter()
    report: dict[str, Any] = {
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": sys.version.split()[0],
            "loadavg_before": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        },
        "build_profile": _core.build_profile(),
        "quick": quick,
    }
    say("soap-bin scene (ours)")
    report["soapbin"] = soapbin(quick)
    ids = list(env_ids or ENV_IDS)
    control = [i for i in ids if not _is_event(i)]
    event = [i for i in ids if _is_event(i)]
    if quick:
        ve = bench(control, sizes=(1, 16), steps=10, threads=(1, 2), reps=2, progress=say)
        ev = bench(
            event,
            sizes=(1,),
            threads=(1,),
            event_steps=1,
            reps=1,
            env_kwargs={"scenario": {"count": 2}},
            event_kwargs={"cell": fast_cell_path()},
            progress=say,
        )
        ve["results"] += ev["results"]
        ve["event_kwargs"] = ev["event_kwargs"]
    else:
        ve = bench(control, sizes=(1, 16, 64), steps=50, threads=(1, 2), reps=3, progress=say)
        ev = bench(event, sizes=(1, 16, 64), threads=(1, 2), event_steps=2, reps=1, progress=say)
        ve["results"] += ev["results"]
    report["vector_env"] = ve
    if quick:
        report["vector_env_episodes"] = episodes_bench(
            event, num_envs=2, threads=(1,), episodes=2,
            env_kwargs={"scenario": {"count": 2}, "cell": fast_cell_path()}, progress=say,
        )
    else:
        report["vector_env_episodes"] = episodes_bench(event, num_envs=16, threads=(1, 2), progress=say)
    say("V1 bin wall time")
    report["v1_bin"] = v1_bin(episodes=v1_episodes or (1 if quick else 5))
    say("memory per env")
    mem_ids = ids[:1] if quick else ids
    report["memory"] = [memory_per_env(i, n=4 if quick else 16) for i in mem_ids]
    if peers:
        from tightpack import peers as peer_mod

        say("the soap-bin scene in PyBullet and MuJoCo")
        report["peers"] = peer_mod.run(("pybullet", "mujoco"), quick)
    report["targets"] = _targets(report)
    report["machine"]["loadavg_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    report["wall_s"] = time.perf_counter() - t_start
    return report


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown(report: dict[str, Any]) -> str:
    """The report as markdown tables: machine, targets, our soap-bin figures
    (with the peers' and the ratios when they ran), V1 bin, vector envs,
    memory."""
    m = report["machine"]
    lines = [
        f"# tightpack bench, {report['date_utc']}",
        "",
        f"Machine: {m['cpu_count']} cores, {m['platform']}, {m['processor']}, Python {m['python']}; "
        f"load average before {_fmt(m.get('loadavg_before'))}, after {_fmt(m.get('loadavg_after'))}. "
        f"Extension built with the {report['build_profile']} profile. quick={report['quick']}. "
        f"Total {report.get('wall_s', 0.0):.0f} s.",
        "",
        "## Targets (issue 5)",
        "",
        "| target | measure | threshold | value | verdict |",
        "|---|---|---|---|---|",
    ]
    for t in report["targets"]:
        lines.append(f"| {t['target']} | {t['measure']} | {t['threshold']} | {_fmt(t['value'])} | {t['verdict']} |")
    ours = report["soapbin"]
    engines = {k: v for k, v in report.get("peers", {}).get("engines", {}).items() if "error" not in v}
    lines += ["", "## Soap-bin scene (median, min-max)", ""]
    head = "| key | ours |" + "".join(f" {e} | ours/{e} |" for e in engines)
    lines += [head, "|---|---|" + "---|---|" * len(engines)]
    keys = [k for k in ours if not k.endswith(("_min", "_max")) and k not in ("meta", "sleeping_on")]
    for k in sorted(keys):
        cell = _fmt(ours[k])
        if f"{k}_min" in ours:
            cell += f" ({_fmt(ours[k + '_min'])}-{_fmt(ours[k + '_max'])})"
        row = [f"`{k}`", cell]
        for e, r in engines.items():
            pk = k
            if k.startswith("C.") and k.endswith(".fast_fps"):
                res = k.split(".")[1]
                cands = [x for x in r if x.startswith(f"C.{res}.") and x.endswith("_fps")]
                pk = max(cands, key=lambda x: r[x] or 0.0) if cands else k
            pv = r.get(pk)
            rat = ours[k] / pv if isinstance(pv, (int, float)) and pv and k[0] in "ABCD" and "displacement" not in k else None
            row += [_fmt(pv) + (f" ({pk.split('.')[-1]})" if pk != k else ""), _fmt(rat)]
        lines.append("| " + " | ".join(row) + " |")
    sl = ours.get("sleeping_on", {})
    if sl:
        lines += [
            "",
            f"Sleeping on: A {_fmt(sl.get('A.steps_per_s'))} steps/s, D {_fmt(sl.get('D.steps_per_s'))} steps/s, "
            f"B {_fmt(sl.get('B.1thread_world_steps_per_s'))} / {_fmt(sl.get('B.2thread_world_steps_per_s'))} "
            "world-steps/s (1 / 2 threads).",
        ]
    if "peers" in report:
        lines += ["", f"Peers' agreement: `{json.dumps(report['peers'].get('agreement', {}), sort_keys=True)}`"]
    v1 = report["v1_bin"]
    lines += [
        "",
        "## Full V1 bin, one thread",
        "",
        f"{v1['episodes']} bins ({v1['noise']} noise, seed {v1['seed']}, cell {v1['cell']}): "
        f"{_fmt(v1['wall_s_per_bin'])} s per bin (min {_fmt(v1['wall_s_per_bin_min'])}, max "
        f"{_fmt(v1['wall_s_per_bin_max'])}); the robot needs {_fmt(v1['robot_time_s_per_bin'])} s; "
        f"slots filled {_fmt(v1['slots_filled_rate'])}, volumetric error {_fmt(v1['volumetric_error_pct'])} %.",
        "",
        "## Vector env (env-steps/s, median of the repetitions)",
        "",
        "| env | N | threads | vec env | raw Rust | Python overhead |",
        "|---|---|---|---|---|---|",
    ]
    for r in report["vector_env"]["results"]:
        lines.append(
            f"| {r['env_id']} | {r['num_envs']} | {r['threads']} | {_fmt(r['python_steps_per_s'])} | "
            f"{_fmt(r['rust_steps_per_s'])} | {100 * r['python_overhead']:.1f} % |"
        )
    if report["vector_env"].get("event_kwargs"):
        lines.append(f"\nPrimitive-level ids ran with {json.dumps(report['vector_env']['event_kwargs'])}.")
    we = report.get("vector_env_episodes")
    if we:
        lines += [
            "",
            "## Primitive-level ids over whole episodes (scripted action, autoreset)",
            "",
            "| env | N | threads | episodes | mean length | env-steps/s |",
            "|---|---|---|---|---|---|",
        ]
        for r in we["results"]:
            lines.append(
                f"| {r['env_id']} | {r['num_envs']} | {r['threads']} | {r['episodes']} | "
                f"{r['mean_episode_length']:.1f} | {_fmt(r['python_steps_per_s'])} |"
            )
        if we.get("env_kwargs"):
            lines.append(f"\nRan with {json.dumps(we['env_kwargs'])}.")
    lines += [
        "",
        "## Memory per env (RSS growth from N = 1 to N, one thread)",
        "",
        "| env | N | MiB per env after reset | after one step | peak RSS at N (MiB) |",
        "|---|---|---|---|---|",
    ]
    for r in report["memory"]:
        n = r.get("num_envs", [None, None])[1]
        peak = r.get("peak_rss_mib", [None, None])[1]
        lines.append(
            f"| {r['env_id']} | {n} | {_fmt(r.get('mib_per_env'))} | {_fmt(r.get('mib_per_env_after_step'))} | {_fmt(peak)} |"
        )
    return "\n".join(lines) + "\n"
