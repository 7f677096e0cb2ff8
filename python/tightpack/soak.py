"""``tightpack soak``: what a long training run and a crash do (issue 17).

Two parts, each written to the report (a dict, saved as JSON, a markdown
table and PNG plots by :func:`write_report`):

``soak``
    Every id in a vector env with same-step autoresets, each in a fresh
    interpreter (so the resident memory is that id's alone): ``motion_steps``
    env steps of ``PackMotion-v0`` (default 10^6) and ``event_steps`` of
    each primitive-level id (default 10^4). Actions: a seeded random walk
    over the action box (the motion id, so the tool travels, touches the pile
    and switches suction), and for the primitive-level ids the scripted
    action in even-numbered envs (the real task, long episodes) and uniform
    random actions in the odd ones (short, odd episodes). Checked on every
    step: non-finite values in any observation (``final_obs`` of finished
    episodes included), reward or info entry (must be 0); observation
    values outside the declared space (must be 0); rewards outside the id's
    declared ``reward_range`` (must be 0). Resident memory (RSS) is sampled
    over the run; growth after warm-up = the rise of the least-squares line
    through the samples after the first 20 % of the steps, from there to the
    end, over its value there (must be under 2 %; judged on runs of at least
    200 vector steps). Determinism: every episode of envs
    0 and N-1 is logged (actions, and a hash of each step's observation,
    reward and flags; a seeded reservoir keeps ``spot_checks`` finished ones
    per env, so the log's memory is bounded); ``spot_checks`` sampled
    finished episodes are rerun
    in a fresh single env from their seed (``reset(seed=s + i)``, then
    ``reset()`` k times for the k-th episode of the env's stream) and must
    match bit for bit.
``crash``
    SIGKILL at ``kills`` uniformly random points of two recording runs: a
    ``tightpack eval --policy v1 --record`` of ``eval_episodes`` bins, and a
    recorded training rollout (a vector env of ``PackMotion-v0`` with
    ``record_dir``, stepped by a seeded random walk). A reference run of each
    (not killed) gives the files every killed run must reproduce: every file
    a killed run finished must be byte-identical to the reference's (the
    references are checked once by re-simulation, ``tightpack replay
    --verify``), and the interrupted file must read (with
    :func:`tightpack.datasets.read_recording`) as an exact prefix of the
    reference's messages, flagged truncated.

``--quick`` (CI) runs 2,400 motion steps (50-step episodes), 64 steps of each
primitive-level id on the 320x240 cell with 2 bars (6-step episodes), and 3 kills of each run.
The verdicts are the same; only the scale differs.

Example::

    tightpack soak --quick --out soak-quick
    tightpack soak --out bench/results/soak-2026-12-18     # about 80 min on 2 cores
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["run", "soak_env", "crash_safety", "markdown", "write_report", "MAX_RSS_GROWTH"]

#: Largest allowed RSS growth after warm-up (fraction).
MAX_RSS_GROWTH = 0.02
#: The first fraction of a soak's steps is warm-up (caches, pools, arenas).
WARMUP_FRACTION = 0.2
#: A run of fewer vector steps reports its RSS growth without judging it
#: (the ``--quick`` scale is shorter than the allocator's purge cycle).
MIN_RSS_ITERATIONS = 200

MOTION_ID = "tightpack/PackMotion-v0"
EVENT_IDS = ("tightpack/PackPlace-v0", "tightpack/PackResidual-v0", "tightpack/PackPrimitive-v1")


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _step_hash(obs: dict[str, np.ndarray], i: int, reward: float, term: bool, trunc: bool) -> str:
    h = hashlib.blake2b(digest_size=16)
    for k in sorted(obs):
        a = np.ascontiguousarray(obs[k][i] if i >= 0 else obs[k])
        h.update(k.encode())
        h.update(a.tobytes())
    h.update(np.float64(reward).tobytes())
    h.update(bytes([bool(term), bool(trunc)]))
    return h.hexdigest()


def _obs_hash(obs: dict[str, np.ndarray], i: int) -> str:
    return _step_hash(obs, i, 0.0, False, False)


class _Checks:
    """Counters of the per-step contracts."""

    def __init__(self, venv: Any):
        self.space = venv.single_observation_space
        self.reward_range = venv.reward_range
        self.nonfinite_obs = 0
        self.out_of_space = 0
        self.nonfinite_reward = 0
        self.reward_out_of_range = 0
        self.nonfinite_info = 0
        self.reward_min = float("inf")
        self.reward_max = float("-inf")
        self.term_min: dict[str, float] = {}
        self.term_max: dict[str, float] = {}

    def obs(self, obs: dict[str, np.ndarray]) -> None:
        for k, a in obs.items():
            if a.dtype.kind == "f":
                self.nonfinite_obs += int(a.size - np.count_nonzero(np.isfinite(a)))
            box = self.space[k]
            self.out_of_space += int(np.count_nonzero((a < box.low) | (a > box.high)))

    def step(self, reward: np.ndarray, info: dict[str, Any]) -> None:
        finite = np.isfinite(reward)
        self.nonfinite_reward += int(reward.size - np.count_nonzero(finite))
        lo, hi = self.reward_range
        self.reward_out_of_range += int(np.count_nonzero((reward < lo) | (reward > hi)))
        if finite.any():
            self.reward_min = min(self.reward_min, float(reward[finite].min()))
            self.reward_max = max(self.reward_max, float(reward[finite].max()))
        for k, v in info.items():
            if k.startswith("_") or not isinstance(v, np.ndarray) or v.dtype.kind != "f":
                continue
            self.nonfinite_info += int(v.size - np.count_nonzero(np.isfinite(v)))
            # rows of envs that just reset hold the new episode's zeros
            live = v[~info["_final_info"]] if "_final_info" in info else v
            if k.startswith("reward/") and live.size:
                v = live
                self.term_min[k] = min(self.term_min.get(k, float("inf")), float(np.nanmin(v)))
                self.term_max[k] = max(self.term_max.get(k, float("-inf")), float(np.nanmax(v)))
        fin = info.get("final_info")
        if isinstance(fin, dict):
            done = info["_final_info"]
            for k, v in fin.items():
                if not k.startswith("_") and isinstance(v, np.ndarray) and v.dtype.kind == "f":
                    self.nonfinite_info += int(v.size - np.count_nonzero(np.isfinite(v)))
                    if k.startswith("reward/") and done.any():
                        self.term_min[k] = min(self.term_min.get(k, float("inf")), float(np.nanmin(v[done])))
                        self.term_max[k] = max(self.term_max.get(k, float("-inf")), float(np.nanmax(v[done])))
        final = info.get("final_obs")
        if final is not None:
            for i in np.flatnonzero(info["_final_obs"]):
                self.obs(final[i])  # one env's observation (no batch axis)

    def as_dict(self) -> dict[str, Any]:
        return {
            "nonfinite_obs_values": self.nonfinite_obs,
            "obs_values_outside_space": self.out_of_space,
            "nonfinite_rewards": self.nonfinite_reward,
            "rewards_outside_range": self.reward_out_of_range,
            "nonfinite_info_values": self.nonfinite_info,
            "reward_range": list(self.reward_range),
            "reward_min": self.reward_min,
            "reward_max": self.reward_max,
            "term_min": self.term_min,
            "term_max": self.term_max,
        }


def spot_check(env_id: str, env_kwargs: dict[str, Any], seed: int, episode: dict[str, Any]) -> dict[str, Any]:
    """Rerun a logged episode in a fresh single env: ``reset(seed=seed)``,
    ``reset()`` ``episode["k"]`` more times (the k-th episode of that seed's
    stream), then the logged actions; ``match`` is True when the first
    observation and every step's observation, reward and flags hash as
    logged (``first_diff_step``: the first that does not, 0 for the first
    observation)."""
    from tightpack.envs import TightpackEnv

    env = TightpackEnv(env_id, num_threads=1, **env_kwargs)
    try:
        o, _ = env.reset(seed=seed)
        for _ in range(int(episode["k"])):
            o, _ = env.reset()
        if _obs_hash(o, -1) != episode["first"]:
            return {"match": False, "first_diff_step": 0}
        for t, (act, want) in enumerate(zip(episode["actions"], episode["hashes"])):
            o, r, te, tr, _ = env.step(np.asarray(act, dtype=np.float32))
            if _step_hash(o, -1, float(r), bool(te), bool(tr)) != want:
                return {"match": False, "first_diff_step": t + 1}
    finally:
        env.close()
    return {"match": True, "first_diff_step": None}


def soak_env(
    env_id: str,
    steps: int,
    num_envs: int = 16,
    num_threads: int = 2,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    spot_checks: int = 3,
    samples: int = 200,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Soak one id in this process (see the module doc); ``steps`` counts env
    steps (``num_envs`` per vector step). Returns the figures and verdicts."""
    from tightpack.envs import TightpackVectorEnv

    kw = dict(env_kwargs or {})
    n = int(num_envs)
    venv = TightpackVectorEnv(env_id, num_envs=n, num_threads=int(num_threads), **kw)
    rng = np.random.default_rng(seed)
    low, high = venv.single_action_space.low, venv.single_action_space.high
    motion = env_id == MOTION_ID
    checks = _Checks(venv)
    obs, _ = venv.reset(seed=seed)
    checks.obs(obs)
    logged = sorted({0, n - 1})
    # per logged env: the open episode (k, actions, hashes) and a reservoir of
    # `keep` finished ones (Algorithm R, seeded): memory stays bounded however
    # long the run (an unbounded log of every episode was 30-50 MB over 10^6
    # motion steps, and read as RSS growth)
    first_hash = {i: _obs_hash(obs, i) for i in logged}
    open_ep: dict[int, dict[str, Any]] = {i: {"k": 0, "first": first_hash[i], "actions": [], "hashes": []} for i in logged}
    finished: dict[int, list[dict[str, Any]]] = {i: [] for i in logged}
    seen = {i: 0 for i in logged}
    keep = max(1, int(spot_checks))
    reservoir_rng = random.Random(seed + 1)
    episodes = 0
    lengths: list[int] = []
    cur = np.zeros(n, dtype=np.int64)
    walk = rng.uniform(low, high, size=(n, low.size)).astype(np.float32)
    iters = max(1, -(-int(steps) // n))
    every = max(1, iters // max(1, samples))
    rss: list[tuple[int, float, int]] = []
    t0 = time.perf_counter()
    for it in range(iters):
        if motion:
            walk = np.clip(walk + rng.normal(0.0, 0.25, size=walk.shape), low, high).astype(np.float32)
            a = walk
        else:
            a = np.asarray(venv._core.batch.baseline_actions(), dtype=np.float32).copy()
            a[1::2] = rng.uniform(low, high, size=a[1::2].shape).astype(np.float32)
        obs, rew, term, trunc, info = venv.step(a)
        checks.obs(obs)
        checks.step(np.asarray(rew, dtype=np.float64), info)
        cur += 1
        done = term | trunc
        for i in logged:
            ep = open_ep[i]
            ep["actions"].append(a[i].tolist())
            if done[i]:
                fo = info["final_obs"][i]
                ep["hashes"].append(_step_hash(fo, -1, float(rew[i]), bool(term[i]), bool(trunc[i])))
                seen[i] += 1
                if len(finished[i]) < keep:
                    finished[i].append(ep)
                else:
                    j = reservoir_rng.randrange(seen[i])
                    if j < keep:
                        finished[i][j] = ep
                open_ep[i] = {"k": ep["k"] + 1, "first": _obs_hash(obs, i), "actions": [], "hashes": []}
            else:
                ep["hashes"].append(_step_hash(obs, i, float(rew[i]), False, False))
        for i in np.flatnonzero(done):
            lengths.append(int(cur[i]))
            cur[i] = 0
            episodes += 1
        if it % every == 0 or it == iters - 1:
            rss.append(((it + 1) * n, time.perf_counter() - t0, _rss_bytes()))
        if progress:
            progress((it + 1) * n, iters * n)
    wall = time.perf_counter() - t0
    venv.close()

    # RSS growth after warm-up: the least-squares line through the samples
    # after the first 20 % of the steps, its rise to the end over its value
    # at 20 % (the allocator returns freed pages in a sawtooth of about
    # +-15 % with a period of some seconds, which a line over many periods
    # averages out and two windows' medians do not).
    total = iters * n
    warm = [r for s, _, r in rss if 0.15 * total <= s <= 0.25 * total] or [rss[0][2]]
    tail = [r for s, _, r in rss if s >= 0.9 * total] or [rss[-1][2]]
    after = [(s, r) for s, _, r in rss if s >= WARMUP_FRACTION * total]
    if len(after) >= 3:
        slope, icept = np.polyfit([a for a, _ in after], [b for _, b in after], 1)
        at_warm = slope * WARMUP_FRACTION * total + icept
        growth = float(slope * (1.0 - WARMUP_FRACTION) * total / at_warm)
    else:
        growth = statistics.median(tail) / statistics.median(warm) - 1.0
    judged = iters >= MIN_RSS_ITERATIONS

    # Determinism spot checks: sampled finished episodes of the logged envs
    pool = [(i, ep) for i in logged for ep in finished[i]]
    pick = random.Random(seed).sample(pool, min(int(spot_checks), len(pool)))
    spots = [
        dict({"env": i, "episode": ep["k"], "seed": seed + i, "steps": len(ep["actions"])}, **spot_check(env_id, kw, seed + i, ep))
        for i, ep in pick
    ]
    c = checks.as_dict()
    verdicts = {
        "finite": c["nonfinite_obs_values"] == 0 and c["nonfinite_rewards"] == 0 and c["nonfinite_info_values"] == 0,
        "in_space": c["obs_values_outside_space"] == 0,
        "reward_in_range": c["rewards_outside_range"] == 0,
        # too short a run to see past the allocator's sawtooth: reported only
        "rss_growth": growth < MAX_RSS_GROWTH if judged else True,
        "deterministic": bool(spots) and all(s["match"] for s in spots),
    }
    return {
        "env_id": env_id,
        "num_envs": n,
        "threads": int(num_threads),
        "env_kwargs": kw,
        "steps": total,
        "episodes": episodes,
        "mean_episode_length": float(np.mean(lengths)) if lengths else None,
        "wall_s": wall,
        "steps_per_s": total / wall,
        "checks": c,
        "rss": {
            "samples": [{"steps": s, "wall_s": w, "rss_bytes": r} for s, w, r in rss],
            "warmup_median_bytes": statistics.median(warm),
            "final_median_bytes": statistics.median(tail),
            "growth": growth,
            "growth_judged": judged,
            "growth_median_windows": statistics.median(tail) / statistics.median(warm) - 1.0,
        },
        "spot_checks": spots,
        "verdicts": verdicts,
        "ok": all(verdicts.values()),
    }


def _worker_main(argv: Sequence[str]) -> int:
    """``python -m tightpack.soak --worker JSON``: soak one id, progress
    lines ``P done total`` on stderr, the result as JSON on stdout."""
    args = json.loads(argv[0])
    last = [0.0]

    def prog(done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] > 0.5 or done >= total:
            last[0] = now
            print(f"P {done} {total}", file=sys.stderr, flush=True)

    res = soak_env(progress=prog, **args)
    print(json.dumps(res))
    return 0


def _run_worker(args: dict[str, Any], label: str, show: bool) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "tightpack.soak", "--worker", json.dumps(args)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    bar = None
    if show:
        try:
            from tqdm import tqdm

            bar = tqdm(total=int(args["steps"]), desc=label, unit="step", file=sys.stderr)
        except ImportError:
            bar = None
    err_lines = []
    assert proc.stderr is not None
    for line in proc.stderr:
        if line.startswith("P "):
            done, total = (int(x) for x in line.split()[1:3])
            if bar is not None:
                bar.total = total
                bar.n = done
                bar.refresh()
        else:
            err_lines.append(line)
    out = proc.stdout.read() if proc.stdout else ""
    rc = proc.wait()
    if bar is not None:
        bar.close()
    if rc != 0:
        raise RuntimeError(f"soak worker for {args['env_id']} failed (exit {rc}): {''.join(err_lines)[-2000:]}")
    return json.loads(out)


# --------------------------------------------------------------------- crash


def _payload(m: Any) -> bytes:
    v = m.value
    if hasattr(v, "SerializeToString"):
        return v.SerializeToString(deterministic=True)
    return json.dumps(v, sort_keys=True).encode()


def _message_keys(path: Path) -> tuple[list[tuple[str, int, int, bytes]], Any]:
    from tightpack import datasets

    rec = datasets.read_recording(path)
    return [(m.topic, m.log_time_ns, m.sequence, _payload(m)) for m in rec.messages], rec


_ROLLOUT = r"""
import json, sys
import numpy as np
from tightpack.envs import TightpackVectorEnv
a = json.loads(sys.argv[1])
venv = TightpackVectorEnv(a["env_id"], num_envs=a["num_envs"], num_threads=1, record_dir=a["dir"], **a["env_kwargs"])
venv.reset(seed=a["seed"])
rng = np.random.default_rng(a["seed"])
lo, hi = venv.single_action_space.low, venv.single_action_space.high
w = rng.uniform(lo, hi, size=(a["num_envs"], lo.size)).astype(np.float32)
for _ in range(a["steps"]):
    w = np.clip(w + rng.normal(0.0, 0.25, size=w.shape), lo, hi).astype(np.float32)
    venv.step(w)
venv.close()
"""


def check_run_files(ref_dir: Path, ref_keys: dict[Path, list[Any]], run_dir: Path) -> dict[str, Any]:
    """Check every recording of a (killed) run in ``run_dir`` against the
    reference run's: a finished file must be byte-identical to the
    reference's of the same name, an unfinished one must read (Python
    reader) as an exact prefix of the reference's messages, and the Rust
    reader (``recording_summary``) must read every file without raising.
    ``ref_keys``: the reference's messages per relative path
    (:func:`_message_keys`)."""
    from tightpack import _core

    files = sorted(q.relative_to(run_dir) for q in run_dir.rglob("*.mcap")) if run_dir.exists() else []
    identical = interrupted = bad = 0
    problems: list[str] = []
    for f in files:
        if f not in ref_keys:
            bad += 1
            problems.append(f"{f}: no such file in the reference run")
            continue
        try:
            keys, rec = _message_keys(run_dir / f)
            _core.recording_summary(str(run_dir / f))
        except Exception as e:  # noqa: BLE001 - any reader failure is the finding
            bad += 1
            problems.append(f"{f}: reader raised {type(e).__name__}: {e}")
            continue
        if rec.finished:
            if (run_dir / f).read_bytes() == (ref_dir / f).read_bytes():
                identical += 1
            else:
                bad += 1
                problems.append(f"{f}: finished but differs from the reference")
        else:
            ref = ref_keys[f]
            if keys == ref[: len(keys)]:
                interrupted += 1
            else:
                bad += 1
                problems.append(f"{f}: unfinished, {len(keys)} messages, not a prefix of the reference's {len(ref)}")
    return {
        "files": len(files),
        "finished_identical": identical,
        "interrupted_prefix": interrupted,
        "bad": bad,
        "problems": problems,
    }


def _crash_one(
    name: str,
    cmd: Callable[[Path], list[str]],
    kills: int,
    seed: int,
    work: Path,
    show: bool,
) -> dict[str, Any]:
    """Reference run, then ``kills`` runs SIGKILLed at uniform random times
    within the reference's wall time; every file checked against the
    reference's."""
    from tightpack import _core

    ref_dir = work / f"{name}-ref"
    t0 = time.perf_counter()
    r = subprocess.run(cmd(ref_dir), capture_output=True, text=True)
    ref_wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{name}: the reference run failed: {r.stderr[-2000:]}")
    ref_files = sorted(p.relative_to(ref_dir) for p in ref_dir.rglob("*.mcap"))
    ref_keys = {p: _message_keys(ref_dir / p)[0] for p in ref_files}
    from tightpack.errors import NotFoundError

    # Pipeline recordings carry a replay log and are checked by re-simulation;
    # env rollouts (no replay log) must at least read back finished.
    verified: dict[str, bool] = {}
    verify_mode = "re-simulation"
    for p in ref_files:
        try:
            ok, _ = _core.verify_recording(str(ref_dir / p))
        except NotFoundError:
            verify_mode = "read back finished (no replay log to re-simulate)"
            ok = _message_keys(ref_dir / p)[1].finished
        verified[str(p)] = bool(ok)
    rng = random.Random(seed)
    runs = []
    bar = None
    if show:
        try:
            from tqdm import tqdm

            bar = tqdm(total=kills, desc=f"kill {name}", unit="kill", file=sys.stderr)
        except ImportError:
            bar = None
    for k in range(kills):
        d = work / f"{name}-kill{k:03d}"
        at = rng.uniform(0.0, ref_wall)
        p = subprocess.Popen(cmd(d), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            p.wait(timeout=at)
            exited = True  # finished before the kill point
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait()
            exited = False
        checked = check_run_files(ref_dir, ref_keys, d)
        runs.append(dict({"kill_at_s": at, "exited_before_kill": exited}, **checked))
        if not checked["problems"]:
            shutil.rmtree(d, ignore_errors=True)  # a run with a problem stays for inspection
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {
        "name": name,
        "reference_wall_s": ref_wall,
        "reference_files": len(ref_files),
        "reference_messages": sum(len(v) for v in ref_keys.values()),
        "reference_verified": verified,
        "reference_check": verify_mode,
        "kills": kills,
        "killed": sum(not r["exited_before_kill"] for r in runs),
        "killed_with_a_file_open": sum(r["interrupted_prefix"] > 0 for r in runs),
        "files_checked": sum(r["files"] for r in runs),
        "finished_identical": sum(r["finished_identical"] for r in runs),
        "interrupted_prefix": sum(r["interrupted_prefix"] for r in runs),
        "bad": sum(r["bad"] for r in runs),
        "runs": runs,
        "ok": all(verified.values()) and bool(ref_files) and sum(r["bad"] for r in runs) == 0,
    }


def crash_safety(
    kills: int = 100,
    seed: int = 0,
    eval_episodes: int = 3,
    rollout_steps: int = 300,
    env_kwargs: dict[str, Any] | None = None,
    eval_args: Sequence[str] = (),
    work_dir: str | None = None,
    show: bool = False,
) -> dict[str, Any]:
    """The ``crash`` part (see the module doc)."""
    tmp = tempfile.TemporaryDirectory(prefix="tightpack-crash-") if work_dir is None else None
    work = Path(work_dir or tmp.name)  # type: ignore[union-attr]
    work.mkdir(parents=True, exist_ok=True)
    py = sys.executable

    def eval_cmd(d: Path) -> list[str]:
        return [
            py, "-m", "tightpack.cli", "eval", "--policy", "v1", "--episodes", str(eval_episodes),
            "--seed", str(seed), "--threads", "1", "--quiet", "--record", str(d), *eval_args,
        ]  # fmt: skip

    rollout_args = {
        "env_id": MOTION_ID,
        "num_envs": 4,
        "seed": seed,
        "steps": int(rollout_steps),
        "env_kwargs": dict({"max_episode_steps": 60}, **(env_kwargs or {})),
    }

    def rollout_cmd(d: Path) -> list[str]:
        return [py, "-c", _ROLLOUT, json.dumps(dict(rollout_args, dir=str(d)))]

    try:
        out = {
            "eval": _crash_one("eval", eval_cmd, kills, seed, work, show),
            "rollout": _crash_one("rollout", rollout_cmd, kills, seed + 1, work, show),
        }
    finally:
        if tmp is not None:
            tmp.cleanup()
    out["ok"] = out["eval"]["ok"] and out["rollout"]["ok"]
    return out


# ---------------------------------------------------------------------- run


def run(
    quick: bool = False,
    motion_steps: int | None = None,
    event_steps: int | None = None,
    num_envs: int = 16,
    threads: int = 2,
    seed: int = 0,
    kills: int | None = None,
    parts: Sequence[str] = ("soak", "crash"),
    show: bool = False,
    checkpoint: str | Path | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    """Both parts (see the module doc); ``quick`` is the CI scale.

    ``checkpoint``: a JSON file the report so far is written to (atomically)
    each time an id or the crash part finishes, so a run that dies keeps
    what it finished. ``resume``: take the finished ids (and the crash part)
    from ``checkpoint`` when it was written with the same settings, and run
    only the rest; the report lists them under ``resumed``."""
    from tightpack.bench import fast_cell_path

    t0 = time.perf_counter()
    report: dict[str, Any] = {
        "quick": bool(quick),
        "seed": seed,
        "cpu_count": os.cpu_count(),
        "loadavg_before": list(os.getloadavg()),
        "command": "tightpack soak" + (" --quick" if quick else ""),
    }
    event_kw: dict[str, Any] = {}
    if quick:
        event_kw = {"cell": fast_cell_path(), "scenario": {"count": 2}, "max_episode_steps": 6}
    ms = int(motion_steps if motion_steps is not None else (2_400 if quick else 1_000_000))
    es = int(event_steps if event_steps is not None else (64 if quick else 10_000))
    k = int(kills if kills is not None else (3 if quick else 100))
    report["settings"] = {
        "quick": bool(quick),
        "seed": seed,
        "num_envs": num_envs,
        "threads": threads,
        "motion_steps": ms,
        "event_steps": es,
        "kills": k,
    }
    done = _resumable(checkpoint, report["settings"]) if resume else {}
    report["resumed"] = []

    def save() -> None:
        if checkpoint is not None:
            _write_atomic(Path(checkpoint), report)

    if "soak" in parts:
        n_event = 4 if quick else num_envs
        motion_kw: dict[str, Any] = {"max_episode_steps": 50} if quick else {}
        jobs = [(MOTION_ID, ms, num_envs if not quick else 8, motion_kw)] + [(e, es, n_event, event_kw) for e in EVENT_IDS]
        report["soak"] = []
        for env_id, steps, n, kw in jobs:
            if env_id in done.get("soak", {}):
                report["soak"].append(done["soak"][env_id])
                report["resumed"].append(env_id)
                continue
            args = {
                "env_id": env_id,
                "steps": steps,
                "num_envs": n,
                "num_threads": threads,
                "seed": seed,
                "env_kwargs": kw,
                "spot_checks": 2 if quick else 3,
            }
            report["soak"].append(_run_worker(args, env_id.split("/")[-1], show))
            save()
    if "crash" in parts and "crash" in done:
        report["crash"] = done["crash"]
        report["resumed"].append("crash")
    elif "crash" in parts:
        extra = ["--count", "2"] if quick else []
        report["crash"] = crash_safety(
            kills=k,
            seed=seed,
            eval_episodes=2 if quick else 3,
            rollout_steps=120 if quick else 300,
            eval_args=extra,
            show=show,
        )
        save()
    report["wall_s"] = time.perf_counter() - t0
    report["loadavg_after"] = list(os.getloadavg())
    report["ok"] = all(s["ok"] for s in report.get("soak", [])) and report.get("crash", {"ok": True})["ok"]
    return report


def _write_atomic(path: Path, report: dict[str, Any]) -> None:
    """``report`` as JSON at ``path``, replaced in one rename (a reader or a
    crash never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=1) + "\n")
    os.replace(tmp, path)


def _resumable(checkpoint: str | Path | None, settings: dict[str, Any]) -> dict[str, Any]:
    """What a checkpoint written with the same ``settings`` finished: its
    soak rows by id and its crash part. Nothing for a missing file, another
    run's settings, or a file that does not parse (said on stderr)."""
    if checkpoint is None or not Path(checkpoint).exists():
        return {}
    try:
        old = json.loads(Path(checkpoint).read_text())
    except (OSError, ValueError) as e:
        print(f"soak: checkpoint {checkpoint} not used ({e})", file=sys.stderr)
        return {}
    if old.get("settings") != settings:
        print(f"soak: checkpoint {checkpoint} has other settings; starting afresh", file=sys.stderr)
        return {}
    out: dict[str, Any] = {"soak": {r["env_id"]: r for r in old.get("soak", [])}}
    if "crash" in old:
        out["crash"] = old["crash"]
    return out


def _mib(b: float) -> str:
    return f"{b / 2**20:.1f}"


def markdown(report: dict[str, Any]) -> str:
    """The report as markdown tables."""
    lines = [f"# `{report['command']}`", ""]
    lines.append(
        f"{report['cpu_count']} cores, load {report['loadavg_before'][0]:.2f} before, "
        f"{report['loadavg_after'][0]:.2f} after; {report['wall_s'] / 60:.1f} min in all. "
        f"Overall: **{'pass' if report['ok'] else 'FAIL'}**."
    )
    if "soak" in report:
        lines += [
            "",
            "## Soak",
            "",
            "| id | N | env steps | episodes | steps/s | non-finite | outside space | reward outside range | "
            "reward min / max (declared) | RSS warm-up -> end (MiB) | growth | spot checks | verdict |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s in report["soak"]:
            c, r = s["checks"], s["rss"]
            nonfinite = c["nonfinite_obs_values"] + c["nonfinite_rewards"] + c["nonfinite_info_values"]
            spots = f"{sum(x['match'] for x in s['spot_checks'])}/{len(s['spot_checks'])}"
            lo, hi = c["reward_range"]
            lines.append(
                f"| {s['env_id'].split('/')[-1]} | {s['num_envs']} | {s['steps']:,} | {s['episodes']:,} | "
                f"{s['steps_per_s']:.1f} | {nonfinite} | {c['obs_values_outside_space']} | "
                f"{c['rewards_outside_range']} | {c['reward_min']:.3g} / {c['reward_max']:.3g} ({lo:.3g}, {hi:.3g}) | "
                f"{_mib(r['warmup_median_bytes'])} -> {_mib(r['final_median_bytes'])} | {100 * r['growth']:+.2f} %"
                f"{'' if r['growth_judged'] else ' (not judged: short run)'} | "
                f"{spots} | {'pass' if s['ok'] else 'FAIL: ' + ', '.join(k for k, v in s['verdicts'].items() if not v)} |"
            )
        lines += ["", f"RSS: medians of the samples between 15 % and 25 % of the steps and of the last 10 %; growth: "
                      f"the least-squares line through the samples after the first {100 * WARMUP_FRACTION:.0f} %, its "
                      f"rise to the end over its value there (limit {100 * MAX_RSS_GROWTH:.0f} %, judged on runs of at "
                      f"least {MIN_RSS_ITERATIONS} vector steps)."]  # fmt: skip
    if "crash" in report:
        lines += [
            "",
            "## Crash safety (SIGKILL at random points)",
            "",
            "| run | reference (files, messages, s) | kills | killed | killed with a file open | files checked | "
            "finished, byte-identical | interrupted, exact prefix | bad | verdict |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name in ("eval", "rollout"):
            c = report["crash"][name]
            lines.append(
                f"| {name} | {c['reference_files']}, {c['reference_messages']:,}, {c['reference_wall_s']:.1f} | "
                f"{c['kills']} | {c['killed']} | {c['killed_with_a_file_open']} | {c['files_checked']} | "
                f"{c['finished_identical']} | "
                f"{c['interrupted_prefix']} | {c['bad']} | {'pass' if c['ok'] else 'FAIL'} |"
            )
            for r in c["runs"]:
                for p in r["problems"]:
                    lines.append(f"|  | problem: {p} ||||||||| ")
    return "\n".join(lines) + "\n"


def write_report(report: dict[str, Any], out: str | Path) -> list[Path]:
    """``soak.json``, ``soak.md`` and ``soak-rss.png`` (RSS over steps, one
    panel per id; needs matplotlib) into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "soak.json", out / "soak.md"]
    written[0].write_text(json.dumps(report, indent=1))
    written[1].write_text(markdown(report))
    if report.get("soak"):
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            return written
        k = len(report["soak"])
        fig, axes = plt.subplots(1, k, figsize=(3.6 * k, 3.0), squeeze=False)
        for ax, s in zip(axes[0], report["soak"]):
            xs = [p["steps"] for p in s["rss"]["samples"]]
            ys = [p["rss_bytes"] / 2**20 for p in s["rss"]["samples"]]
            ax.plot(xs, ys, lw=1)
            ax.axvspan(0, WARMUP_FRACTION * s["steps"], color="0.9", label="warm-up")
            after = [(x, y) for x, y in zip(xs, ys) if x >= WARMUP_FRACTION * s["steps"]]
            if len(after) >= 3:
                fit = np.polyfit([a for a, _ in after], [b for _, b in after], 1)
                ax.plot([after[0][0], after[-1][0]], np.polyval(fit, [after[0][0], after[-1][0]]), "r--", lw=1, label="fit")
            ax.set_title(f"{s['env_id'].split('/')[-1]}: {100 * s['rss']['growth']:+.2f} %", fontsize=9)
            ax.set_xlabel("env steps")
            ax.set_ylabel("RSS (MiB)")
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        p = out / "soak-rss.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        written.append(p)
    return written


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "--worker":
        sys.exit(_worker_main(sys.argv[2:]))
    print("usage: tightpack soak [--quick] (this module's --worker is internal)", file=sys.stderr)
    sys.exit(2)
