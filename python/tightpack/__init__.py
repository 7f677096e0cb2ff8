"""tightpack: vectorized robot tight-packing environments over a Rust core.

Importing the package registers the environment ids with gymnasium::

    import gymnasium as gym
    import tightpack  # noqa: F401

    env = gym.make("tightpack/PackMotion-v0")
    venv = gym.make_vec("tightpack/PackMotion-v0", num_envs=16)
"""

from __future__ import annotations

from tightpack import errors
from tightpack._core import __version__
from tightpack.envs import ENV_IDS, TightpackEnv, TightpackVectorEnv
from tightpack.errors import (
    ActionError,
    ConfigError,
    InternalError,
    NotFoundError,
    ScenarioError,
    TightpackError,
    TightpackIOError,
)
from tightpack.registration import register_envs

register_envs()

__all__ = [
    "__version__",
    "errors",
    "ENV_IDS",
    "TightpackEnv",
    "TightpackVectorEnv",
    "register_envs",
    "ActionError",
    "ConfigError",
    "InternalError",
    "NotFoundError",
    "ScenarioError",
    "TightpackError",
    "TightpackIOError",
]
