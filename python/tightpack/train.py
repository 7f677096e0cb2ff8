"""Training and evaluation of SB3 policies on the tightpack envs (``[train]`` extra).

``tightpack train`` and ``policies/train.py`` call :func:`train`;
``tightpack evaluate`` calls :func:`evaluate`. Hyperparameters come from a
YAML file with one section per env id (the defaults ship with the package:
``tightpack/hyperparams/ppo.yaml``, linked from ``policies/hyperparams``)::

    tightpack/PackMotion-v0:
      n_envs: 16
      env_kwargs: {image_size: 64}
      policy: MultiInputPolicy
      model: {n_steps: 256, batch_size: 512, learning_rate: 3.0e-4}
      policy_kwargs: {net_arch: [128, 128]}
      normalize: {norm_obs: true, norm_reward: true}
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from tightpack.evaluation import SCRIPTED_POLICIES
from tightpack.seeding import check_seed

__all__ = [
    "ALGOS",
    "SCRIPTED_POLICIES",
    "TRAIN_SEED_BOUND",
    "load_hyperparams",
    "train",
    "evaluate",
    "summarize_episodes",
]

#: Algorithms with hyperparameter files.
ALGOS = ("ppo", "sac")

#: Training seeds lie in ``[0, 2**32)``: :func:`train` seeds numpy's global
#: generator (SB3's ``set_random_seed``), which takes no larger seed.
TRAIN_SEED_BOUND = 2**32


def load_hyperparams(path: str | Path, env_id: str) -> dict[str, Any]:
    """The section of ``env_id`` in the YAML file at ``path``."""
    import yaml

    from tightpack.errors import ConfigError, NotFoundError

    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of env ids")
    if env_id not in data:
        raise NotFoundError(f"{path}: no hyperparameters for {env_id} (has: {', '.join(map(str, data))})")
    section = dict(data[env_id])
    allowed = {"n_envs", "env_kwargs", "policy", "model", "policy_kwargs", "normalize", "total_timesteps"}
    unknown = set(section) - allowed
    if unknown:
        raise ConfigError(f"{path} [{env_id}]: unknown keys {sorted(unknown)}; allowed {sorted(allowed)}")
    return section


def _image_keys(obs_space) -> list[str]:
    return [k for k, s in obs_space.spaces.items() if len(s.shape) == 3]


def _make_vec(env_id: str, n_envs: int, seed: int, env_kwargs: dict[str, Any], normalize: dict[str, Any] | None):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from tightpack.sb3 import make_sb3_vec_env

    venv = VecMonitor(make_sb3_vec_env(env_id, num_envs=n_envs, seed=seed, **env_kwargs))
    if normalize:
        keys = [k for k in venv.observation_space.spaces if k not in _image_keys(venv.observation_space)]
        venv = VecNormalize(venv, norm_obs_keys=keys, **normalize)
    return venv


def train(
    env_id: str,
    algo: str,
    hyperparams: dict[str, Any],
    *,
    total_timesteps: int | None = None,
    seed: int = 0,
    log_dir: str | Path = "runs",
    eval_freq: int = 10_000,
    eval_episodes: int = 5,
    checkpoint_freq: int = 50_000,
    progress_bar: bool = True,
    device: str = "auto",
    verbose: int = 0,
    extra_callbacks: list[Any] | None = None,
) -> Path:
    """Train ``algo`` (``ppo`` or ``sac``) on ``env_id`` with TensorBoard
    logging, periodic checkpoints and an evaluation callback on a separate,
    differently seeded env. Returns the path of the final model zip (the
    ``VecNormalize`` statistics, if any, are saved beside it).
    ``extra_callbacks`` (SB3 callbacks) run after those, e.g. a wall-time
    budget that stops the run (``tightpack compare --budget-min``). ``seed``
    is an integer in ``[0, 2**32)`` (:data:`TRAIN_SEED_BOUND`)."""
    seed = check_seed(seed, "seed", bound=TRAIN_SEED_BOUND)
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from tightpack.errors import ConfigError

    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ConfigError(f"algo {algo!r}: allowed {sorted(classes)}")
    set_random_seed(seed)
    hp = dict(hyperparams)
    n_envs = int(hp.get("n_envs", 8))
    env_kwargs = dict(hp.get("env_kwargs", {}))
    normalize = hp.get("normalize")
    steps = int(total_timesteps if total_timesteps is not None else hp.get("total_timesteps", 100_000))
    run_dir = Path(log_dir) / f"{env_id.replace('/', '_')}_{algo}_seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(
        json.dumps({"env_id": env_id, "algo": algo, "seed": seed, "total_timesteps": steps, "hyperparams": hp}, indent=2)
    )

    venv = _make_vec(env_id, n_envs, seed, env_kwargs, normalize)
    eval_env = _make_vec(env_id, 1, seed + 1_000_003, env_kwargs, normalize)
    if isinstance(eval_env, VecNormalize):
        eval_env.training = False
        eval_env.norm_reward = False

    policy_kwargs = dict(hp.get("policy_kwargs", {}))
    if env_kwargs.get("image_dtype") == "float32":
        policy_kwargs.setdefault("normalize_images", False)
    model = classes[algo](
        hp.get("policy", "MultiInputPolicy"),
        venv,
        seed=seed,
        tensorboard_log=str(run_dir / "tb"),
        policy_kwargs=policy_kwargs or None,
        device=device,
        verbose=verbose,
        **dict(hp.get("model", {})),
    )
    callbacks = CallbackList(
        [
            CheckpointCallback(max(checkpoint_freq // n_envs, 1), str(run_dir / "checkpoints"), name_prefix=algo),
            EvalCallback(
                eval_env,
                n_eval_episodes=eval_episodes,
                eval_freq=max(eval_freq // n_envs, 1),
                best_model_save_path=str(run_dir / "best"),
                log_path=str(run_dir / "eval"),
                deterministic=True,
                verbose=verbose,
            ),
            *(extra_callbacks or []),
        ]
    )
    model.learn(total_timesteps=steps, callback=callbacks, progress_bar=progress_bar, tb_log_name=algo)
    final = run_dir / "final_model.zip"
    model.save(final)
    if isinstance(venv, VecNormalize):
        venv.save(str(run_dir / "vecnormalize.pkl"))
    venv.close()
    eval_env.close()
    return final


def evaluate(
    env_id: str,
    policy: str,
    *,
    episodes: int = 10,
    seed: int = 0,
    num_envs: int = 2,
    deterministic: bool = True,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of ``policy`` (``"random"``, ``"zero"``,
    ``"scripted-v1"`` — the V1 pipeline's own decisions in the id's action
    space: V2's own placement plan for ``PackPlace-v0``, V1's own decision
    for ``PackPrimitive-v1``, the zero residual (V1 exactly) for
    ``PackResidual-v0``; ``"scripted"`` is the same — or the path of an SB3
    model zip) on ``env_id`` and report the metrics: those of
    :func:`summarize_episodes` plus the paper's metrics of
    :func:`tightpack.evaluation.summarize` (the one evaluation, ``tightpack
    eval --env ID``).

    Episode ``k`` is seeded ``seed + k`` and runs on one of
    ``min(num_envs, episodes)`` worker envs, so the result does not depend
    on the worker count or timing.
    """
    from tightpack.evaluation import run_env_episodes, summarize

    t0 = time.perf_counter()
    records = run_env_episodes(
        env_id,
        policy,
        episodes=episodes,
        seed=seed,
        workers=num_envs,
        env_kwargs=env_kwargs,
        deterministic=deterministic,
    )
    wall = time.perf_counter() - t0
    noise = str((env_kwargs or {}).get("noise", "low"))  # the env options' default
    paper = summarize(records, policy=policy, env_id=env_id, noise=noise, seed=seed)
    legacy = summarize_episodes(env_id, policy, seed, records, wall)
    return {**paper, **legacy}


def summarize_episodes(
    env_id: str, policy: str, seed: int, results: list[dict[str, Any]], wall_time_s: float
) -> dict[str, Any]:
    """The report of :func:`evaluate` (also of a deployed policy) from the
    per-episode records (``return``, ``length``, ``success``,
    ``slots_filled``, ``slot_error_m``)."""
    rets = np.array([r["return"] for r in results])
    return {
        "env_id": env_id,
        "policy": policy,
        "episodes": len(results),
        "seed": seed,
        "mean_return": float(rets.mean()),
        "std_return": float(rets.std()),
        "mean_length": float(np.mean([r["length"] for r in results])),
        "success_rate": float(np.mean([r["success"] for r in results])),
        "slots_filled_mean": float(np.mean([r["slots_filled"] for r in results])),
        "slot_error_mm_mean": 1000.0 * float(np.mean([r["slot_error_m"] for r in results])),
        "wall_time_s": wall_time_s,
        "per_episode": results,
    }


def _load_model(path: Path):
    """Load a PPO or SAC zip (the class is read from the zip's ``data`` record)."""
    import zipfile

    from stable_baselines3 import PPO, SAC

    from tightpack.errors import ConfigError

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ConfigError(f"{path} is not an SB3 model zip: {e}") from e
    module = str(data.get("policy_class", {}).get("__module__", ""))
    cls = SAC if ".sac." in module else PPO
    return cls.load(path, device="cpu")
