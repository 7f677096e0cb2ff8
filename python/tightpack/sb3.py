"""A stable-baselines3 ``VecEnv`` over the Rust batch (needs the ``[train]`` extra).

SB3 does not accept gymnasium vector envs; :class:`TightpackSB3VecEnv` speaks
SB3's protocol directly: same-step autoreset, the finished episode's last
observation in ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]``
for step-limit ends. It works under ``VecMonitor`` and ``VecNormalize``.

A panic in the Rust core surfaces from ``step_wait`` (so from ``learn``) as
:class:`tightpack.errors.InternalError`, a ``TightpackError``, never as pyo3's
``PanicException``: training stops on the bug with a message naming the env
and the call. The other environments have stepped; a caller that catches the
error may go on stepping (the env that panicked starts its next episode at
the next step) or call ``reset()``.

A float32 image (``image_dtype="float32"``) needs
``policy_kwargs={"normalize_images": False}`` for ``MultiInputPolicy``
(the images are metres, not [0, 255]); the default uint8 images work as is.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from tightpack.envs import BatchCore, spaces_from_spec

__all__ = ["TightpackSB3VecEnv", "make_sb3_vec_env"]


class TightpackSB3VecEnv(VecEnv):
    """``num_envs`` environments of ``env_id`` for SB3 (options as for
    :class:`tightpack.envs.TightpackVectorEnv`)."""

    def __init__(
        self,
        env_id: str,
        num_envs: int = 1,
        num_threads: int = 0,
        render_mode: str | None = None,
        **options: Any,
    ):
        self.render_mode = render_mode
        self.env_id = env_id
        self._core = BatchCore(env_id, num_envs, num_threads, options)
        obs_space, act_space = spaces_from_spec(self._core.spec)
        super().__init__(self._core.num_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._was_reset = False

    # --- the SB3 protocol -------------------------------------------------
    def reset(self):
        n = self.num_envs
        if not self._was_reset and all(s is None for s in self._seeds):
            # SB3 seeds explicitly through seed(); unseeded means random.
            base = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
            seeds: list[int | None] = [base + i for i in range(n)]
        else:
            seeds = list(self._seeds)
        self._core.reset(seeds)
        self._was_reset = True
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [self._core.info_dict(i) for i in range(n)]
        return self._core.obs_copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        c = self._core
        c.step(self._actions, autoreset=True, batched=True)
        dones = c.terminated | c.truncated
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if dones[i]:
                info = c.info_dict(i, final=True)
                info["terminal_observation"] = c.final_obs_copy(i)
                info["TimeLimit.truncated"] = bool(c.truncated[i] and not c.terminated[i])
                self.reset_infos[i] = c.info_dict(i)
            else:
                info = c.info_dict(i)
            infos.append(info)
        return c.obs_copy(), c.reward.copy(), dones.copy(), infos

    def close(self) -> None:
        self._core.close()  # finishes rollout recordings (record_dir)

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        return [self._core.batch.render(i) for i in range(self.num_envs)]

    # --- attribute access: the batch is one object, "sub-envs" share it ---
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]


def make_sb3_vec_env(env_id: str, num_envs: int = 1, seed: int | None = None, **kwargs: Any) -> TightpackSB3VecEnv:
    """A seeded :class:`TightpackSB3VecEnv` (env ``i`` gets ``seed + i``)."""
    env = TightpackSB3VecEnv(env_id, num_envs=num_envs, **kwargs)
    if seed is not None:
        env.seed(seed)
    return env
