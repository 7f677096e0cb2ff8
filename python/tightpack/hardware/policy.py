"""A learned policy on the cell: ``tightpack deploy --policy PATH.zip --env
ID`` for ``tightpack/PackPlace-v0``, ``PackResidual-v0``,
``PackPrimitive-v1`` and ``PackMotion-v0``.

:func:`deploy_policy_env` runs a stable-baselines3 policy (or the action
space's scripted baseline, ``scripted-v1``) on the emulated cell or the real
one through ``tightpack._core.CellPolicyEnv``: one step is the id's own step
function through the hardware stack (PackPlace: a scripted pipeline step
whose placement the policy's ADAPTIVEPUSH parameters describe; PackResidual:
a V1 step with the policy's bounded residual on its waypoints; PackPrimitive:
V1's pending decision by the action, then V1 up to its next decision), and the observation comes from
the cell's cameras (the arm moved home out of view), never from simulator
ground truth. The result has the keys of ``tightpack eval --env ID``
(:func:`tightpack.train.evaluate`: the paper's metrics of each episode's
final capture, with intervals) plus ``deploy`` (what the hardware did,
one entry per episode), ``final_metrics`` (the paper's metrics of each
episode's final state) and ``pipeline`` (the scripted pipeline's counters
inside the steps).

``tightpack/PackMotion-v0`` (tool velocities at ``control_hz``) runs each
step as one motion to the integrated tool target, planned and checked
through the cell's safety envelope (a refused step holds the tool); its
observation is the cell's cameras as they see the scene then (the arm in
view) and the commanded velocity. It has no scripted baseline
(``scripted-v1`` is refused). Each step starts and ends at rest: streaming
setpoints through the FRI motion controller is not built yet.

A model trained with ``normalize`` (VecNormalize) sees its observations
normalized with the statistics saved beside it (``vecnormalize.pkl``,
:func:`tightpack.evaluation.load_normalizer`), as in ``tightpack eval``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DEPLOYABLE_ENV_IDS", "deploy_policy_env"]

#: The env ids whose policies can run on the cell.
DEPLOYABLE_ENV_IDS: tuple[str, ...] = (
    "tightpack/PackPlace-v0",
    "tightpack/PackResidual-v0",
    "tightpack/PackPrimitive-v1",
    "tightpack/PackMotion-v0",
)

_SCRIPTED = ("scripted-v1", "scripted")


def _check_spaces(model: Any, obs_space: Any, act_space: Any, path: str) -> None:
    """Refuse a model whose spaces differ from the deployed env's."""
    from tightpack.errors import ConfigError

    ms = model.observation_space
    if set(ms.spaces) != set(obs_space.spaces):
        raise ConfigError(
            f"policy {path}: observation keys {sorted(ms.spaces)} differ from the env's {sorted(obs_space.spaces)}"
        )
    for k, s in obs_space.spaces.items():
        m = ms.spaces[k]
        if m.shape != s.shape or m.dtype != s.dtype:
            raise ConfigError(
                f"policy {path}: observation `{k}` is {m.dtype}{m.shape} in the model, {s.dtype}{s.shape} in the env "
                "(pass the training's --env-kwargs, e.g. image_size)"
            )
    if model.action_space.shape != act_space.shape:
        raise ConfigError(f"policy {path}: action shape {model.action_space.shape}, the env's is {act_space.shape}")


def deploy_policy_env(
    env_id: str,
    policy: str,
    *,
    cell_toml: str | None = None,
    hardware_toml: str | None = None,
    scenario_toml: str | None = None,
    seed: int = 0,
    episodes: int = 1,
    noise: str = "none",
    dry_run: bool = False,
    record_dir: str | None = None,
    emulate: bool = False,
    camera: Any = None,
    faults_json: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    deterministic: bool = True,
    emulator: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run ``policy`` (an SB3 model zip, or ``scripted-v1``: the action
    space's scripted baseline from the cell's captures) for ``episodes``
    episodes of ``env_id`` on the cell; episode ``i`` uses seed ``seed + i``
    (in emulation the pile of that seed). Arguments as for
    ``tightpack._core.deploy_policy``; ``env_kwargs`` are the training's env
    options (the observation's image size and dtype, the step limit);
    ``emulator`` overrides fields of the hardware config's ``[emulator]``
    section in emulation (``{"realtime": True}``: the realtime rehearsal).
    Returns the metrics dict (see the module docs)."""
    from tightpack import _core
    from tightpack.envs import spaces_from_spec
    from tightpack.errors import ConfigError

    if env_id not in DEPLOYABLE_ENV_IDS:
        raise ConfigError(f"env {env_id!r}: only {', '.join(DEPLOYABLE_ENV_IDS)} can be deployed on the cell")
    if episodes < 1:
        raise ConfigError(f"episodes = {episodes}, allowed >= 1")
    from tightpack.seeding import check_seed

    seed = check_seed(seed, "seed", count=episodes)
    if env_id == "tightpack/PackMotion-v0" and policy in _SCRIPTED:
        raise ConfigError(
            f"policy {policy!r}: no scripted policy acts in {env_id}'s tool velocities; pass an SB3 model zip"
        )
    model = None
    if policy not in _SCRIPTED:
        path = Path(policy)
        if not (path.suffix == ".zip" and path.exists()):
            raise ConfigError(f"policy {policy!r}: not an existing SB3 model zip, nor 'scripted-v1'")
        from tightpack.train import _load_model

        model = _load_model(path)
    from tightpack.evaluation import load_normalizer

    norm = load_normalizer(policy) if model is not None else None
    kwargs = json.dumps(env_kwargs or {})
    results: list[dict[str, Any]] = []
    deploys: list[dict[str, Any]] = []
    finals: list[dict[str, Any]] = []
    pipelines: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    from tightpack.evaluation import episode_record, final_from_metrics, push_mm_per_placement

    for ep in range(episodes):
        t_ep = time.perf_counter()
        env = _core.CellPolicyEnv(
            env_id,
            kwargs,
            cell_toml,
            hardware_toml,
            scenario_toml,
            seed + ep,
            noise,
            dry_run,
            record_dir,
            emulate,
            camera,
            faults_json,
            Path(policy).name,
            json.dumps(emulator) if emulator else None,
        )
        obs_space, act_space = spaces_from_spec(env.spec())
        if model is not None and ep == 0:
            _check_spaces(model, obs_space, act_space, policy)
        low, high = act_space.low, act_space.high
        ret, length, term, info = 0.0, 0, False, {}
        while not env.ended():
            obs = env.observe()
            if model is not None:
                action, _ = model.predict(norm(obs) if norm else obs, deterministic=deterministic)
                action = np.clip(np.asarray(action, dtype=np.float32).reshape(-1), low, high)
            else:
                action = np.asarray(env.baseline_action(), dtype=np.float32)
            reward, term, trunc, info = env.step(action.tolist())
            ret += reward
            length += 1
        rep = json.loads(env.finish())
        stats = rep["pipeline"]
        results.append(
            episode_record(
                ep,
                seed + ep,
                ret=ret,
                length=length,
                terminated=bool(term),
                info=info,
                final=final_from_metrics(rep["final_metrics"]),
                corrections=float(stats.get("corrections", 0)),
                topples=float(stats.get("topples", 0)),
                wall_time_s=time.perf_counter() - t_ep,
                push_mm_per_placement=push_mm_per_placement(stats),
            )
        )
        deploys.append(rep["deploy"])
        finals.append(rep["final_metrics"])
        pipelines.append(rep["pipeline"])
    from tightpack.evaluation import summarize
    from tightpack.train import summarize_episodes

    wall = time.perf_counter() - t0
    return {
        **summarize(results, policy=policy, env_id=env_id, noise=noise, seed=seed),
        **summarize_episodes(env_id, policy, seed, results, wall),
        "deploy": deploys,
        "final_metrics": finals,
        "pipeline": pipelines,
    }
