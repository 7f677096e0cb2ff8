"""The exception hierarchy and its mapping from the core's error variants."""

from __future__ import annotations

import gymnasium as gym
import pytest

import tightpack
from tightpack import _core, errors
from tightpack.envs import TightpackEnv


@pytest.mark.parametrize(
    "cls, builtin",
    [
        (errors.ConfigError, ValueError),
        (errors.ScenarioError, ValueError),
        (errors.ActionError, ValueError),
        (errors.NotFoundError, LookupError),
        (errors.TightpackIOError, OSError),
        (errors.InternalError, RuntimeError),
    ],
)
def test_every_error_is_a_tightpack_error_and_its_builtin(cls, builtin):
    assert issubclass(cls, errors.TightpackError)
    assert issubclass(cls, builtin)


@pytest.mark.parametrize(
    "kind, cls",
    [
        ("config", errors.ConfigError),
        ("parse", errors.ConfigError),
        ("scenario", errors.ScenarioError),
        ("command", errors.ActionError),
        ("not_found", errors.NotFoundError),
        ("io", errors.TightpackIOError),
        ("internal", errors.InternalError),
    ],
)
def test_core_error_variants_map_to_one_class_each(kind, cls):
    with pytest.raises(cls) as exc:
        _core._raise_core_error(kind, "the message")
    assert type(exc.value) is cls
    if kind == "config":
        # Config errors name the dotted field and the allowed range.
        assert "physics.dt_s" in str(exc.value) and "(0, 0.1]" in str(exc.value)
    else:
        assert "the message" in str(exc.value)


def test_unknown_env_id_is_not_found():
    with pytest.raises(errors.NotFoundError, match="PackNothing"):
        TightpackEnv("tightpack/PackNothing-v0")


def test_unknown_option_is_a_config_error_naming_it(env_id):
    with pytest.raises(errors.ConfigError, match="imag_size"):
        TightpackEnv(env_id, imag_size=64)


@pytest.mark.parametrize(
    "options, field",
    [
        ({"image_size": 4}, "image_size"),
        ({"control_hz": 0.0}, "control_hz"),
        ({"success_tolerance_m": -1.0}, "success_tolerance_m"),
        ({"image_dtype": "int16"}, "int16"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
    ],
)
def test_bad_option_values_are_config_errors(env_id, options, field):
    with pytest.raises(errors.ConfigError, match=field):
        TightpackEnv(env_id, **options)


def test_missing_cell_file_is_an_io_error(env_id, tmp_path):
    with pytest.raises(errors.TightpackIOError, match="nope.toml"):
        TightpackEnv(env_id, cell=str(tmp_path / "nope.toml"))


def test_bad_cell_file_is_a_config_error(env_id, tmp_path):
    p = tmp_path / "cell.toml"
    p.write_text("[physics]\ndt_s = -1.0\n")
    with pytest.raises(errors.ConfigError, match="dt_s"):
        TightpackEnv(env_id, cell=str(p))


def test_ids_are_registered_with_gymnasium():
    for env_id in tightpack.ENV_IDS:
        assert env_id in gym.registry
        assert gym.spec(env_id).vector_entry_point == "tightpack.envs:TightpackVectorEnv"
