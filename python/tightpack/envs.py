"""gymnasium environments over the Rust batch.

* :class:`TightpackEnv` — one environment (``gymnasium.make(id)``).
* :class:`TightpackVectorEnv` — a native :class:`gymnasium.vector.VectorEnv`
  over the Rust batch (``gymnasium.make_vec(id, num_envs=N)``), stepping every
  world in parallel with the GIL released, autoreset mode ``SAME_STEP``.

Both are thin: the Rust core owns the simulation, validates actions and
writes observations straight into numpy arrays allocated here. Options are
keyword arguments forwarded to the core (unknown ones raise
:class:`~tightpack.errors.ConfigError` naming them): ``cell`` (path of a cell
TOML), ``scenario`` (dict of scenario fields), ``image_size`` (64),
``image_dtype`` (``"uint8"`` or ``"float32"``), ``max_episode_steps``,
``pipeline_steps_per_object`` (6, ``tightpack eval``'s budget: PackPlace-v0's
pipeline budget and PackResidual-v0's default step limit, 1-100),
``control_hz`` (10), ``camera_noise`` (True), ``success_tolerance_m`` (0.01),
``noise`` (``"low"``; the Sec. VI-E execution and perception noise of the ids
that run the scripted primitives: ``"none"``, ``"low"``, ``"high"``), and the
testing knob ``fault_injection`` (``{"seed": S, "panic_at_step": K}``: the
env panics inside step ``K`` (from 1; 0: inside the reset) of every episode
reset with seed ``S``, see ``scripted/src/gym/fault.rs``; for tests of the
panic safety below, never for training).

The ids:

* ``tightpack/PackMotion-v0`` — tool velocity (x, y, z, yaw) and suction at 10 Hz.
* ``tightpack/PackPlace-v0`` — one step is one placement decision: the
  scripted pipeline (V2) picks, topples when needed and lifts the next
  object, then stops at its placement decision (the observation is its
  snapshot of B_goal); the action sets TIGHTPUSHPLACE's two push stages
  (pre-push offset, raise, push; slot frame) and a yaw correction. The
  scripted action is V2's own plan (its episodes are V2's runs).
* ``tightpack/PackPrimitive-v1`` — one step is one of V1's decisions: which
  ranked candidate to pick, TOPPLE's offset, the placement (as PackPlace), or
  a fine correction (a residual on the push or pull, or stop); the
  observation's ``decision`` field names the pending kind and ``candidates``
  lists the ranked objects at a pick. The scripted action is V1's own
  decision (its episodes are V1's runs). ``PackPrimitive-v0`` was replaced.
* ``tightpack/PackResidual-v0`` — one step of the V1 pipeline with a bounded
  residual on its waypoints; the zero action is the scripted pipeline exactly.

The Rust modules ``scripted/src/gym/{place,primitive,residual}.rs`` document
each action component with its units and bounds.

Recording: ``record_dir=DIR`` (handled here, not by the core's options)
writes every episode of every environment as one MCAP file into ``DIR``
(observations, actions, rewards and their terms, done flags; read back
with :class:`tightpack.datasets.McapEpisodes`). A file is finished when its
episode ends, at the next reset, or at ``close()``.

Seeding: ``reset(seed=s)`` starts environment ``i`` of a vector env at seed
``s + i`` (the single env at ``s``); ``reset()`` moves on to the next episode
of each environment's own seed stream, as do automatic resets. Rollouts are
therefore identical for any batch size and thread count. Seeds are integers
in ``[0, 2**63)`` (a vector env's ``s + num_envs - 1`` too); any other seed
raises :class:`~tightpack.errors.ConfigError` naming the range
(:mod:`tightpack.seeding`).

Panics: a bug in the Rust core that panics under a call never surfaces as
pyo3's ``PanicException`` (a ``BaseException``); it is raised as
:class:`~tightpack.errors.InternalError` (a ``TightpackError``) whose message
names the env id, the env index and the env's call that panicked (``step``,
``reset``, ``write_obs``, ...). In a vector env the other environments
complete the call normally (bit-identical to a run without the panic); the
one that panicked has its episode abandoned and needs a reset: the next
``step()`` starts its next episode (same-step autoreset resets it before
applying its action, on the next seed of its stream), or ``reset()`` resets
every environment. The single env raises
``TightpackError("... call reset() before step()")`` on the next ``step()``
until it is reset.
"""

from __future__ import annotations

import json
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tightpack import _core
from tightpack.errors import ActionError, InternalError, TightpackError
from tightpack.seeding import SEED_BOUND, check_seed

__all__ = [
    "ENV_IDS",
    "TightpackEnv",
    "TightpackVectorEnv",
    "BatchCore",
    "spaces_from_spec",
    "check_actions",
]

#: Every registered environment id.
ENV_IDS: tuple[str, ...] = tuple(_core.env_ids())

_SEED_BOUND = SEED_BOUND


def spaces_from_spec(spec: dict[str, Any]) -> tuple[spaces.Dict, spaces.Box]:
    """The single-environment observation and action spaces of a core spec."""
    obs = {}
    for f in spec["obs"]:
        dtype = np.dtype(f["dtype"])
        shape = tuple(f["shape"])
        obs[f["name"]] = spaces.Box(
            low=np.full(shape, f["low"], dtype=dtype),
            high=np.full(shape, f["high"], dtype=dtype),
            shape=shape,
            dtype=dtype,
        )
    action = spaces.Box(
        low=np.asarray(spec["action_low"], dtype=np.float32),
        high=np.asarray(spec["action_high"], dtype=np.float32),
        dtype=np.float32,
    )
    return spaces.Dict(obs), action


def check_actions(actions: Any, num_envs: int, action_dim: int, batched: bool) -> np.ndarray:
    """Validate the container of an action: array-like, real floating dtype,
    shape ``(action_dim,)`` (single env) or ``(num_envs, action_dim)``.

    Returns a C-contiguous float32 ``(num_envs, action_dim)`` array. Values
    (finiteness, bounds) are checked by the core, which names the component.
    Raises :class:`ActionError` naming the problem.
    """
    try:
        arr = np.asarray(actions)
    except (TypeError, ValueError) as e:  # ragged nested sequences
        raise ActionError(f"action is not array-like: {e}") from e
    if arr.dtype.kind != "f":
        raise ActionError(f"action dtype is {arr.dtype}, expected a floating-point dtype (float32)")
    want = (num_envs, action_dim) if batched else (action_dim,)
    if arr.shape != want:
        raise ActionError(f"action shape is {arr.shape}, expected {want}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.ascontiguousarray(arr, dtype=np.float32).reshape(num_envs, action_dim)
    return out


def _dumps(options: dict[str, Any]) -> str:
    try:
        return json.dumps(options)
    except TypeError as e:
        from tightpack.errors import ConfigError

        raise ConfigError(f"environment options must be JSON-serializable: {e}") from e


class BatchCore:
    """The numpy buffers bound to a Rust batch (shared by the gymnasium and
    SB3 wrappers). ``obs`` and ``final_obs`` are dicts of ``(N, *shape)``
    arrays that every reset/step overwrites in place."""

    def __init__(self, env_id: str, num_envs: int, num_threads: int, options: dict[str, Any]):
        from tightpack.errors import ConfigError

        if int(num_envs) < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)) or num_threads < 0:
            raise ConfigError(f"num_threads must be an integer >= 0 (0 = all cores), got {num_threads!r}")
        options = dict(options)
        record_dir = options.pop("record_dir", None)
        self.record_dir: str | None = None if record_dir is None else str(record_dir)
        self.batch = _core.Batch(env_id, int(num_envs), int(num_threads), _dumps(options), self.record_dir)
        self.spec: dict[str, Any] = self.batch.spec
        self.num_envs = int(num_envs)
        self.names = [f["name"] for f in self.spec["obs"]]
        self.info_keys: list[str] = list(self.spec["info_keys"])
        self.action_dim = len(self.spec["action_low"])
        n = self.num_envs

        def alloc() -> dict[str, np.ndarray]:
            return {f["name"]: np.zeros((n, *f["shape"]), dtype=np.dtype(f["dtype"])) for f in self.spec["obs"]}

        self.obs = alloc()
        self.final_obs = alloc()
        k = len(self.info_keys)
        self.reward = np.zeros(n, dtype=np.float32)
        self.terminated = np.zeros(n, dtype=np.bool_)
        self.truncated = np.zeros(n, dtype=np.bool_)
        self.info = np.zeros((n, k), dtype=np.float64)
        self.final_info = np.zeros((n, k), dtype=np.float64)
        self.batch.bind(
            [self.obs[k_] for k_ in self.names],
            [self.final_obs[k_] for k_ in self.names],
            self.reward,
            self.terminated,
            self.truncated,
            self.info,
            self.final_info,
        )

    def reset(self, seeds: Sequence[int | None]) -> None:
        """Reset every environment (see the module doc for seeds; each must
        be ``None`` or an integer in ``[0, 2**63)``)."""
        self.batch.reset([None if s is None else check_seed(s) for s in seeds])

    def step(self, actions: Any, autoreset: bool, batched: bool) -> None:
        """Validate and apply actions."""
        a = check_actions(actions, self.num_envs, self.action_dim, batched)
        self.batch.step(a, autoreset)

    def obs_copy(self, i: int | None = None) -> dict[str, np.ndarray]:
        """A copy of the current observation (of env ``i``, or batched)."""
        if i is None:
            return {k: v.copy() for k, v in self.obs.items()}
        return {k: v[i].copy() for k, v in self.obs.items()}

    def final_obs_copy(self, i: int) -> dict[str, np.ndarray]:
        """A copy of env ``i``'s last observation of its finished episode."""
        return {k: v[i].copy() for k, v in self.final_obs.items()}

    def info_dict(self, i: int, final: bool = False) -> dict[str, float]:
        """Env ``i``'s info vector as a dict of floats."""
        row = (self.final_info if final else self.info)[i]
        return {k: float(v) for k, v in zip(self.info_keys, row)}

    def close(self) -> list[str]:
        """Finish the open episode recordings (``record_dir``); returns their paths."""
        if self.record_dir is None:
            return []
        return list(self.batch.stop_recording())


class TightpackEnv(gym.Env):
    """One tightpack environment (see the module doc for options and seeding)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, env_id: str, render_mode: str | None = None, num_threads: int = 1, **options: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            from tightpack.errors import ConfigError

            raise ConfigError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        self._core = BatchCore(env_id, 1, num_threads, options)
        self.observation_space, self.action_space = spaces_from_spec(self._core.spec)
        self.env_id = env_id
        self.max_episode_steps = int(self._core.spec["max_episode_steps"])
        lo, hi = self._core.spec["reward_range"]
        #: Bounds of one step's reward (every reward lies inside; the Rust
        #: ``reward::reward_range`` derives them from the terms' weights).
        self.reward_range = (float(lo), float(hi))
        period = float(self._core.spec["step_period_s"])  # 0 for event-driven ids (one step per placement)
        self.metadata = dict(self.metadata, render_fps=max(1, round(1.0 / period)) if period > 0 else 1)
        self._needs_reset = True
        self._was_reset = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            seed = check_seed(seed, "reset(seed=...)")
        super().reset(seed=seed)
        if seed is None and not self._was_reset:
            # First reset without a seed: draw one from gymnasium's generator
            # (itself randomly seeded) so unseeded envs differ between runs.
            seed = int(self.np_random.integers(_SEED_BOUND))
        self._needs_reset = True  # until the core's reset succeeds
        self._core.reset([seed])
        self._was_reset = True
        self._needs_reset = False
        return self._core.obs_copy(0), self._core.info_dict(0)

    def step(self, action: Any):
        if self._needs_reset:
            raise TightpackError(
                "the episode is over, never started or was abandoned after an InternalError: "
                "call reset() before step()"
            )
        try:
            self._core.step(action, autoreset=False, batched=False)
        except InternalError:
            # The core panicked inside this env's step: its episode is abandoned.
            self._needs_reset = True
            raise
        terminated = bool(self._core.terminated[0])
        truncated = bool(self._core.truncated[0])
        self._needs_reset = terminated or truncated
        return (
            self._core.obs_copy(0),
            float(self._core.reward[0]),
            terminated,
            truncated,
            self._core.info_dict(0),
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._core.batch.render(0)

    def close(self) -> None:
        self._core.close()
        super().close()


class TightpackVectorEnv(VectorEnv):
    """``num_envs`` tightpack environments stepped in parallel by the Rust
    batch; autoreset ``SAME_STEP`` (``info["final_obs"]`` / ``info["final_info"]``
    hold the finished episodes' last observation and info)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        env_id: str,
        num_envs: int = 1,
        render_mode: str | None = None,
        num_threads: int = 0,
        copy: bool = True,
        **options: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            from tightpack.errors import ConfigError

            raise ConfigError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        self._core = BatchCore(env_id, num_envs, num_threads, options)
        self.env_id = env_id
        self.num_envs = self._core.num_envs
        self.copy = copy
        self.single_observation_space, self.single_action_space = spaces_from_spec(self._core.spec)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        lo, hi = self._core.spec["reward_range"]
        #: Bounds of one step's reward of each environment.
        self.reward_range = (float(lo), float(hi))
        self._was_reset = False

    def _obs(self) -> dict[str, np.ndarray]:
        return self._core.obs_copy() if self.copy else self._core.obs

    def _infos(self) -> dict[str, Any]:
        ones = np.ones(self.num_envs, dtype=np.bool_)
        infos: dict[str, Any] = {}
        for j, k in enumerate(self._core.info_keys):
            infos[k] = self._core.info[:, j].copy()
            infos["_" + k] = ones.copy()
        return infos

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        if isinstance(seed, (int, np.integer)):
            base = check_seed(seed, "reset(seed=...)", count=n)
            super().reset(seed=base)
            seeds: list[int | None] = [base + i for i in range(n)]
        elif seed is None:
            if not self._was_reset:
                super().reset(seed=None)
                base = int(self.np_random.integers(_SEED_BOUND - n))
                seeds = [base + i for i in range(n)]
            else:
                seeds = [None] * n
        else:
            seeds = list(seed)
            if len(seeds) != n:
                from tightpack.errors import ConfigError

                raise ConfigError(f"reset(seed=list) needs {n} seeds, got {len(seeds)}")
            seeds = [None if s is None else check_seed(s, f"reset(seed=[...])[{i}]") for i, s in enumerate(seeds)]
            first = next((s for s in seeds if s is not None), None)
            super().reset(seed=first)
        self._core.reset(seeds)
        self._was_reset = True
        return self._obs(), self._infos()

    def step(self, actions: Any):
        """Step every environment (same-step autoreset). An
        :class:`~tightpack.errors.InternalError` (a panic in one env) leaves
        the other environments stepped; the failed one starts its next
        episode at the next ``step()`` (see the module doc)."""
        if not self._was_reset:
            raise TightpackError("call reset() before step()")
        c = self._core
        c.step(actions, autoreset=True, batched=True)
        terminated = c.terminated.copy()
        truncated = c.truncated.copy()
        infos = self._infos()
        done = terminated | truncated
        if done.any():
            final_obs = np.full(self.num_envs, fill_value=None, dtype=object)
            final_info: dict[str, Any] = {}
            for j, k in enumerate(c.info_keys):
                final_info[k] = np.where(done, c.final_info[:, j], 0.0)
                final_info["_" + k] = done.copy()
            for i in np.flatnonzero(done):
                final_obs[i] = c.final_obs_copy(int(i))
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
        return self._obs(), c.reward.copy(), terminated, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._core.batch.render(i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self._core.close()
