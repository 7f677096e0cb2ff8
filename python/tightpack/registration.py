"""Registration of the tightpack ids with gymnasium (done on ``import tightpack``)."""

from __future__ import annotations

import gymnasium as gym

from tightpack.envs import ENV_IDS

__all__ = ["register_envs"]


def register_envs() -> None:
    """Register every id: ``gymnasium.make(id)`` builds a :class:`TightpackEnv`,
    ``gymnasium.make_vec(id, num_envs=N)`` the native :class:`TightpackVectorEnv`.

    The step limit is enforced by the core (``max_episode_steps`` option), so
    no ``TimeLimit`` wrapper is added.
    """
    for env_id in ENV_IDS:
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="tightpack.envs:TightpackEnv",
            vector_entry_point="tightpack.envs:TightpackVectorEnv",
            kwargs={"env_id": env_id},
            max_episode_steps=None,
            nondeterministic=False,
        )
