"""One evaluation for scripted pipelines and env policies alike (``tightpack eval``).

A run is ``episodes`` episodes, episode ``k`` on the scenario of seed
``seed + k`` — the same piles for every policy, so a learned policy and the
pipeline stand on one table. Every report has the paper's metrics (Sec. VI-B)
of each episode's final state under the same keys, with the mean and a 95 %
interval over episodes:

* ``slots_filled_rate`` — fraction of slots satisfying Eq. 1;
* ``transfer_success_rate`` — fraction of objects that ended in B_goal;
* ``all_slots_filled_rate`` — fraction of episodes with every slot filled;
* ``volumetric_error_pct`` — volumetric error of the final B_goal capture;
* ``adi_mm_mean`` — mean ADI of the placed objects (episodes with at least
  one object in B_goal);
* ``recall_5mm``, ``recall_10mm``, ``recall_20mm`` — pose recall;
* ``corrections_per_bin``, ``topples_per_bin`` — where the policy reports
  them (the pipelines, and the ids whose steps count them), else ``None``;
* ``push_mm_per_placement`` — the planar push length the placements
  commanded (TIGHTPUSHPLACE's stages, or the action's), per object placed
  (Fig. 9's push displacement; ``None`` without a placement or where the id
  does not count it);
* ``damage_contacts_per_bin``, ``drops_per_bin`` — contacts above
  ``tool.damage_force_n`` and objects falling off the cup (ground truth);
* ``sim_time_s_per_bin`` and ``wall_time_s``.

Policies: ``v1`` .. ``v5`` run the scripted pipeline itself (the Rust
``tightpack eval`` loop); on an env id (``env_id``), ``scripted-v1`` (the
id's scripted action: the zero residual of ``PackResidual-v0`` is V1 bit for
bit), ``random``, ``zero`` or the path of an SB3 zip. An env episode ends as
a pipeline run does (every slot filled, the pipeline done or giving up, or
the step budget), and the env scores its end
as the pipeline run is scored: the ``episode/*`` entries of the last step's
info.

Episodes run on ``workers`` single environments in threads (the Rust step
releases the GIL), each episode seeded by its index: the numbers do not
depend on the worker count.
"""

from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable

import numpy as np

from tightpack.seeding import check_seed

__all__ = [
    "PAPER_KEYS",
    "PIPELINES",
    "SCRIPTED_POLICIES",
    "interval95",
    "run_env_episodes",
    "run_pipeline_episodes",
    "episode_record",
    "load_normalizer",
    "final_from_metrics",
    "push_mm_per_placement",
    "summarize",
    "evaluate",
    "markdown_table",
]

#: The per-episode metrics every report carries (means and intervals).
PAPER_KEYS: tuple[str, ...] = (
    "slots_filled_rate",
    "transfer_success_rate",
    "all_slots_filled_rate",
    "volumetric_error_pct",
    "adi_mm_mean",
    "recall_5mm",
    "recall_10mm",
    "recall_20mm",
    "corrections_per_bin",
    "topples_per_bin",
    "push_mm_per_placement",
    "damage_contacts_per_bin",
    "drops_per_bin",
    "sim_time_s_per_bin",
)

#: The scripted pipelines (Sec. VI-C).
PIPELINES: tuple[str, ...] = ("v1", "v2", "v3", "v4", "v5")

#: Names of an id's scripted action (``baseline_actions`` of the core).
SCRIPTED_POLICIES: tuple[str, ...] = ("scripted-v1", "scripted")


def interval95(values: list[float]) -> list[float]:
    """A 95 % interval of the mean (normal approximation, 1.96 standard
    errors); the point itself for fewer than two values."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return [float("nan"), float("nan")]
    m = float(v.mean())
    if v.size < 2:
        return [m, m]
    h = 1.96 * float(v.std(ddof=1)) / math.sqrt(v.size)
    return [m - h, m + h]


def _progress(total: int, desc: str, enabled: bool):
    """A tqdm bar on stderr when tqdm is installed and ``enabled``."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm comes with the train extra
        return None
    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)


def load_normalizer(model_path: str | Path) -> Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None:
    """The observation normalization a model was trained with: the
    ``VecNormalize`` statistics ``tightpack train`` saves as
    ``vecnormalize.pkl`` in the run folder (beside ``final_model.zip``, one
    level above ``best/`` and ``checkpoints/``), frozen; ``None`` when the
    run had none. Evaluation and deployment apply it to every observation
    before ``predict``, as the policy saw them in training."""
    import pickle

    path = Path(model_path)
    for d in (path.parent, path.parent.parent):
        p = d / "vecnormalize.pkl"
        if p.is_file():
            with open(p, "rb") as f:
                vn = pickle.load(f)
            vn.training = False
            return lambda obs: vn.normalize_obs(obs)
    return None


def _load_policy(policy: str) -> Any:
    from tightpack.errors import ConfigError

    if policy in ("random", "zero", *SCRIPTED_POLICIES):
        return None
    path = Path(policy)
    if not path.exists():
        raise ConfigError(
            f"policy {policy!r}: not one of {', '.join(PIPELINES)}, 'scripted-v1' ('scripted'), "
            "'random', 'zero' or an existing model zip"
        )
    from tightpack.train import _load_model

    return _load_model(path)


def episode_record(
    episode: int,
    seed: int,
    *,
    ret: float,
    length: int,
    terminated: bool,
    info: dict[str, float],
    final: dict[str, float] | None,
    corrections: float | None,
    topples: float | None,
    wall_time_s: float,
    push_mm_per_placement: float | None = None,
) -> dict[str, Any]:
    """The record of one env episode (simulated or deployed): how it ended,
    its last info's ``success`` / ``slots_filled`` / ``slot_error_m``, and
    the paper's metrics of its final state from ``final`` (the ``episode/*``
    info without the prefix, or :func:`final_from_metrics` of a deployment;
    ``None``: not scored, the paper's keys read ``None``)."""
    rec: dict[str, Any] = {
        "episode": episode,
        "seed": seed,
        "return": float(ret),
        "length": int(length),
        "terminated": bool(terminated),
        "success": bool(info.get("success", 0.0) > 0.5),
        "slots_filled": float(info.get("slots_filled", 0.0)),
        "slot_error_m": float(info.get("slot_error_m", 0.0)),
        "scored": final is not None,
        **{k: None for k in PAPER_KEYS},
        "sim_time_s_per_bin": float(info.get("sim_time_s", 0.0)),
        "wall_time_s": float(wall_time_s),
    }
    if final is not None:
        moved = final.get("transfer_success_rate", 0.0)
        rec.update(
            slots_filled_rate=final.get("slots_filled_rate", 0.0),
            transfer_success_rate=moved,
            all_slots_filled_rate=float(final.get("slots_filled_rate", 0.0) >= 1.0),
            volumetric_error_pct=final.get("volumetric_error_pct", 0.0),
            adi_mm_mean=final.get("adi_mm_mean") if moved > 0 else None,
            recall_5mm=final.get("recall_5mm", 0.0),
            recall_10mm=final.get("recall_10mm", 0.0),
            recall_20mm=final.get("recall_20mm", 0.0),
            damage_contacts_per_bin=final.get("damage_contacts"),
            drops_per_bin=final.get("drops"),
        )
    rec["corrections_per_bin"] = corrections
    rec["topples_per_bin"] = topples
    rec["push_mm_per_placement"] = push_mm_per_placement
    return rec


def push_mm_per_placement(stats: dict[str, Any]) -> float | None:
    """``push_mm_per_placement`` of a pipeline's counters (``PolicyStats``:
    ``push_distance_m`` over ``transfers``); ``None`` without a transfer."""
    transfers = stats.get("transfers", 0)
    return 1000.0 * float(stats.get("push_distance_m", 0.0)) / transfers if transfers > 0 else None


def final_from_metrics(m: dict[str, Any]) -> dict[str, float]:
    """The ``final`` of :func:`episode_record` from the paper's metrics of a
    final capture as the Rust core reports them (``EpisodeMetrics``: a
    deployment's ``final_metrics``). The ground-truth event counts are not
    part of it."""
    rec = m.get("pose_recall", {})
    out = {
        "slots_filled_rate": m["slots_filled"] / max(1, m["num_slots"]),
        "transfer_success_rate": m["objects_transferred"] / max(1, m["num_objects"]),
        "volumetric_error_pct": float(m["volumetric_error_pct"]),
        "recall_5mm": float(rec.get("5", 0.0)),
        "recall_10mm": float(rec.get("10", 0.0)),
        "recall_20mm": float(rec.get("20", 0.0)),
    }
    if m.get("adi_mm_mean") is not None:
        out["adi_mm_mean"] = float(m["adi_mm_mean"])
    return out


def run_env_episodes(
    env_id: str,
    policy: str,
    *,
    episodes: int,
    seed: int = 0,
    workers: int = 2,
    env_kwargs: dict[str, Any] | None = None,
    deterministic: bool = True,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run ``policy`` on ``env_id``, episode ``k`` seeded ``seed + k``; one
    record per episode (in episode order) with the paper's metrics of its
    final state (``None`` for ``PackMotion-v0``, which has no final-state
    scoring), its return, length and how it ended."""
    from tightpack.envs import TightpackEnv
    from tightpack.errors import ConfigError

    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    seed = check_seed(seed, "seed", count=episodes)
    model = _load_policy(policy)
    norm = load_normalizer(policy) if model is not None else None
    kwargs = dict(env_kwargs or {})
    n = max(1, min(int(workers), episodes))
    envs = [TightpackEnv(env_id, **kwargs) for _ in range(n)]
    keys = list(envs[0]._core.info_keys)
    # PackMotion-v0 has no final-state scoring: its records carry None there
    scored = "episode/final" in keys
    low, high = envs[0].action_space.low, envs[0].action_space.high
    bar = _progress(episodes, f"eval {env_id.split('/')[-1]} {policy}", progress)

    def one(k: int, env: TightpackEnv) -> dict[str, Any]:
        rng = np.random.default_rng([seed, k])
        obs, _ = env.reset(seed=seed + k)
        ret, length, sums = 0.0, 0, {"corrections": 0.0, "topples": 0.0, "push_m": 0.0}
        placed = 0.0
        t0 = time.perf_counter()
        while True:
            if model is not None:
                a, _ = model.predict(norm(obs) if norm else obs, deterministic=deterministic)
                a = np.clip(np.asarray(a, dtype=np.float32).reshape(low.shape), low, high)
            elif policy in SCRIPTED_POLICIES:
                a = env._core.batch.baseline_actions()[0]
            elif policy == "random":
                a = rng.uniform(low, high).astype(np.float32)
            else:
                a = np.zeros(low.shape, dtype=np.float32)
            obs, r, term, trunc, info = env.step(a)
            ret += float(r)
            length += 1
            for s in sums:
                sums[s] += float(info.get(s, 0.0))
            # objects placed this step: `placed` (PackPlace, PackPrimitive) or `transfers` (PackResidual)
            placed += float(info.get("placed", info.get("transfers", 0.0)))
            if term or trunc:
                break
        f = {k_[len("episode/") :]: float(v) for k_, v in info.items() if k_.startswith("episode/")}
        return episode_record(
            k,
            seed + k,
            ret=ret,
            length=length,
            terminated=bool(term),
            info=info,
            final=f if scored and f.get("final", 0.0) > 0.5 else None,
            corrections=sums["corrections"] if "corrections" in keys else None,
            topples=sums["topples"] if "topples" in keys else None,
            wall_time_s=time.perf_counter() - t0,
            push_mm_per_placement=(
                1000.0 * sums["push_m"] / placed if "push_m" in keys and placed > 0 else None
            ),
        )

    # worker w runs episodes w, w + n, ... on its own env
    def worker(w: int) -> list[dict[str, Any]]:
        out = []
        for k in range(w, episodes, n):
            out.append(one(k, envs[w]))
            if bar is not None:
                bar.update(1)
        return out

    try:
        with ThreadPoolExecutor(max_workers=n) as pool:
            parts = list(pool.map(worker, range(n)))
    finally:
        for e in envs:
            e.close()
        if bar is not None:
            bar.close()
    return sorted((r for p in parts for r in p), key=lambda r: r["episode"])


def run_pipeline_episodes(
    version: str,
    *,
    noise: str,
    episodes: int,
    seed: int = 0,
    threads: int = 0,
    cell_toml: str | None = None,
    scenario_toml: str | None = None,
    record: str | None = None,
    mask: bool = True,
) -> tuple[list[dict[str, Any]], dict[str, Any], str]:
    """Run the scripted pipeline ``version`` (``tightpack eval``'s loop in
    Rust); the per-episode records (the keys of :func:`run_env_episodes`),
    the Rust report and its text table."""
    from tightpack import _core
    from tightpack.errors import ConfigError

    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    seed = check_seed(seed, "seed", count=episodes)
    text, table = _core.evaluate_scripted(
        version, noise, episodes, seed, threads, cell_toml, scenario_toml, record, mask
    )
    rep = json.loads(text)
    records = []
    for k, e in enumerate(rep["per_episode"]):
        m, stats = e["metrics"], e["log"]["stats"]
        f = final_from_metrics(m)
        records.append(
            {
                "episode": k,
                "seed": int(e["seed"]),
                "length": int(e["log"]["steps"]),
                "success": bool(m["success"]),
                **{key: f[key] for key in ("slots_filled_rate", "transfer_success_rate", "volumetric_error_pct")},
                "all_slots_filled_rate": float(bool(m["success"])),
                "adi_mm_mean": f.get("adi_mm_mean"),
                **{key: f[key] for key in ("recall_5mm", "recall_10mm", "recall_20mm")},
                "corrections_per_bin": float(stats["corrections"]),
                "topples_per_bin": float(stats["topples"]),
                "push_mm_per_placement": push_mm_per_placement(stats),
                "damage_contacts_per_bin": float(e.get("damage_contacts", 0)),
                "drops_per_bin": float(e.get("drops", 0)),
                "sim_time_s_per_bin": float(e["sim_time_s"]),
                "wall_time_s": float(e["wall_time_s"]),
                "terminal_failure": e["log"].get("terminal_failure"),
            }
        )
    return records, rep, table


def summarize(records: list[dict[str, Any]], **meta: Any) -> dict[str, Any]:
    """The report: ``meta`` (policy, env_id, noise, seed, ...), the episode
    count, the mean of each of :data:`PAPER_KEYS` (``None`` where no episode
    has it), its 95 % interval under ``intervals``, and the records."""
    out: dict[str, Any] = dict(meta)
    out["episodes"] = len(records)
    out["intervals"] = {}
    for k in PAPER_KEYS:
        vals = [r.get(k) for r in records if r.get(k) is not None]
        if not vals:
            out[k] = None
            continue
        out[k] = float(np.mean(vals))
        out["intervals"][k] = interval95(vals)
    out["pose_recall"] = {t: out[f"recall_{t}mm"] for t in ("5", "10", "20")}
    if records and "return" in records[0]:
        rets = [r["return"] for r in records]
        out["mean_return"] = float(np.mean(rets))
        out["intervals"]["mean_return"] = interval95(rets)
        out["mean_length"] = float(np.mean([r["length"] for r in records]))
    out["wall_time_s"] = float(sum(r.get("wall_time_s", 0.0) for r in records))
    out["per_episode"] = records
    return out


def evaluate(
    policy: str,
    *,
    env_id: str | None = None,
    noise: str = "low",
    episodes: int = 20,
    seed: int = 0,
    workers: int = 2,
    env_kwargs: dict[str, Any] | None = None,
    cell_toml: str | None = None,
    scenario_toml: str | None = None,
    mask: bool = True,
    progress: bool = False,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Evaluate one policy (see the module doc) and summarize it."""
    from tightpack.errors import ConfigError

    if policy in PIPELINES:
        records, rep, _ = run_pipeline_episodes(
            policy,
            noise=noise,
            episodes=episodes,
            seed=seed,
            threads=workers,
            cell_toml=cell_toml,
            scenario_toml=scenario_toml,
            mask=mask,
        )
        out = summarize(records, policy=policy, env_id=None, noise=noise, seed=seed)
        out["failures"] = rep.get("failures", {})
        out["picks_per_transfer"] = rep.get("picks_per_transfer")
        out["robot_time_s_per_bin"] = rep.get("robot_time_s_per_bin")
        return out
    if env_id is None:
        raise ConfigError(f"policy {policy!r} runs on an env id: pass --env ID (or a pipeline v1..v5)")
    kwargs = dict(env_kwargs or {})
    kwargs.setdefault("noise", noise)
    if cell_toml is not None or scenario_toml is not None:
        raise ConfigError("--cell/--scenario apply to the pipelines; pass env options with --env-kwargs")
    if say is not None:
        say(f"{env_id} {policy}: {episodes} episodes, noise {kwargs['noise']}")
    records = run_env_episodes(
        env_id, policy, episodes=episodes, seed=seed, workers=workers, env_kwargs=kwargs, progress=progress
    )
    return summarize(records, policy=policy, env_id=env_id, noise=kwargs["noise"], seed=seed)


def _fmt(v: Any, ci: list[float] | None, digits: int) -> str:
    if v is None:
        return "-"
    s = f"{v:.{digits}f}"
    if ci is not None and all(math.isfinite(x) for x in ci) and ci[1] > ci[0]:
        s += f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
    return s


def markdown_table(reports: list[dict[str, Any]]) -> str:
    """One row per report: the paper's metrics with their 95 % intervals."""
    cols = [
        ("slots_filled_rate", "slots filled", 3),
        ("transfer_success_rate", "transfers", 3),
        ("volumetric_error_pct", "vol. error %", 2),
        ("adi_mm_mean", "ADI mm", 1),
        ("recall_5mm", "recall@5mm", 3),
        ("recall_10mm", "recall@10mm", 3),
        ("corrections_per_bin", "corrections/bin", 1),
        ("push_mm_per_placement", "push mm/placement", 1),
        ("damage_contacts_per_bin", "damage/bin", 2),
    ]
    head = "| policy | env | noise | episodes | " + " | ".join(c[1] for c in cols) + " |"
    sep = "|" + "---|" * (4 + len(cols))
    rows = [head, sep]
    for r in reports:
        cells = [_fmt(r.get(k), r.get("intervals", {}).get(k), d) for k, _, d in cols]
        env = (r.get("env_id") or "pipeline").split("/")[-1]
        rows.append(f"| {r['policy']} | {env} | {r['noise']} | {r['episodes']} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"
