"""No panic reaches Python (issue 12, item 7): a Rust panic under any call is
an :class:`~tightpack.errors.InternalError` (a ``TightpackError``, never
pyo3's ``PanicException``) naming the env and the call; in a vector env the
other environments complete the step bit-identically, and the env that
panicked recovers at the next step or reset. The panics are triggered with
the ``fault_injection`` testing option."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tightpack import _core, errors
from tightpack.errors import ConfigError, InternalError, TightpackError

from conftest import FAST

ID = "tightpack/PackMotion-v0"


def fault(seed: int, step: int) -> dict:
    return {"fault_injection": {"seed": seed, "panic_at_step": step}}


def test_internal_error_is_a_tightpack_error_and_a_runtime_error():
    assert issubclass(InternalError, TightpackError)
    assert issubclass(InternalError, RuntimeError)
    assert "InternalError" in errors.__all__


def test_a_panic_under_the_boundary_guard_is_an_internal_error():
    with pytest.raises(TightpackError) as exc:
        _core._raise_core_error("panic", "deliberate boom")
    assert type(exc.value) is InternalError
    assert "_raise_core_error" in str(exc.value) and "deliberate boom" in str(exc.value)
    with pytest.raises(InternalError, match="the message"):
        _core._raise_core_error("internal", "the message")


def _rows(obs: dict[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
    return {k: v[i].copy() for k, v in obs.items()}


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_make_vec_panic_in_one_env_leaves_the_others_bit_identical():
    n, seed = 4, 40
    # Env 2 resets with seed 42 and panics inside step 3 of that episode.
    faulty = gym.make_vec(ID, num_envs=n, num_threads=2, **FAST, **fault(seed + 2, 3))
    clean = gym.make_vec(ID, num_envs=n, num_threads=2, **FAST)
    obs_f, _ = faulty.reset(seed=seed)
    obs_c, _ = clean.reset(seed=seed)
    assert all(_same(_rows(obs_f, i), _rows(obs_c, i)) for i in range(n))
    rng = np.random.default_rng(0)
    for t in range(8):
        actions = rng.uniform(faulty.action_space.low, faulty.action_space.high).astype(np.float32)
        obs_c, rew_c, term_c, trunc_c, _ = clean.step(actions)
        if t == 2:
            with pytest.raises(TightpackError) as exc:
                faulty.step(actions)
            assert type(exc.value) is InternalError
            msg = str(exc.value)
            assert f"{ID} env 2 (of 4): `step` panicked" in msg, msg
            assert "panic in step 3 of the episode seeded 42" in msg, msg
            assert "needs a reset" in msg, msg
            core = faulty.unwrapped._core
            assert core.batch.needs_reset == [False, False, True, False]
            # The other envs' rows of the shared buffers were written.
            for i in (0, 1, 3):
                assert _same(_rows(core.obs, i), _rows(obs_c, i)), (t, i)
                assert core.reward[i] == rew_c[i]
                assert (core.terminated[i], core.truncated[i]) == (term_c[i], trunc_c[i])
            assert core.truncated[2] and not core.terminated[2] and core.reward[2] == 0.0
            continue
        obs_f, rew_f, term_f, trunc_f, _ = faulty.step(actions)
        for i in (0, 1, 3):
            assert _same(_rows(obs_f, i), _rows(obs_c, i)), (t, i)
        np.testing.assert_array_equal(rew_f[[0, 1, 3]], rew_c[[0, 1, 3]])
        np.testing.assert_array_equal(term_f[[0, 1, 3]], term_c[[0, 1, 3]])
        np.testing.assert_array_equal(trunc_f[[0, 1, 3]], trunc_c[[0, 1, 3]])
    # The next step recovered env 2 (a new episode); reset recovers all.
    assert faulty.unwrapped._core.batch.needs_reset == [False] * n
    obs_f, _ = faulty.reset(seed=seed + 100)
    obs_c, _ = clean.reset(seed=seed + 100)
    assert all(_same(_rows(obs_f, i), _rows(obs_c, i)) for i in range(n))
    faulty.close()
    clean.close()


def test_make_single_env_panic_in_step_then_reset_recovers():
    env = gym.make(ID, **FAST, **fault(7, 2))
    clean = gym.make(ID, **FAST)
    env.reset(seed=7)
    clean.reset(seed=7)
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    env.step(a)
    with pytest.raises(TightpackError) as exc:
        env.step(a)
    assert type(exc.value) is InternalError
    assert "env 0 (of 1): `step` panicked" in str(exc.value)
    # Until it is reset, the env refuses to step.
    with pytest.raises(TightpackError, match=r"call reset\(\)"):
        env.step(a)
    obs, _ = env.reset(seed=8)
    obs_c, _ = clean.reset(seed=8)
    assert _same(obs, obs_c)
    for _ in range(3):
        out, out_c = env.step(a), clean.step(a)
        assert _same(out[0], out_c[0]) and out[1:4] == out_c[1:4]
    # Deterministic: the same seed panics at the same step again.
    env.reset(seed=7)
    env.step(a)
    with pytest.raises(InternalError):
        env.step(a)
    env.close()
    clean.close()


def test_panic_in_reset_is_an_internal_error_naming_reset():
    env = gym.make(ID, **FAST, **fault(5, 0))
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    env.reset(seed=4)
    env.step(a)
    with pytest.raises(InternalError, match=r"env 0 \(of 1\): `reset` panicked.*reset of the episode seeded 5"):
        env.reset(seed=5)
    with pytest.raises(TightpackError, match=r"call reset\(\)"):
        env.step(a)
    env.reset(seed=6)
    env.step(a)
    env.close()


@pytest.mark.parametrize(
    "value, want",
    [
        ({"seed": 1, "panic_at": 2}, "unknown field `panic_at`"),
        ({"seed": 1}, "missing field `panic_at_step`"),
        ({"seed": -1, "panic_at_step": 2}, "-1"),
        (3, "invalid type"),
    ],
)
def test_bad_fault_injection_is_a_config_error_naming_the_field(value, want):
    with pytest.raises(ConfigError, match="fault_injection") as exc:
        gym.make(ID, **FAST, fault_injection=value)
    assert want in str(exc.value)


def test_sb3_vec_env_step_raises_internal_error_then_goes_on():
    pytest.importorskip("stable_baselines3")
    from tightpack.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(ID, num_envs=2, seed=10, **FAST, **fault(11, 1))
    venv.reset()
    zero = np.zeros((2, *venv.action_space.shape), dtype=np.float32)
    with pytest.raises(InternalError, match=r"env 1 \(of 2\): `step` panicked"):
        venv.step(zero)
    obs, rew, done, infos = venv.step(zero)
    assert len(infos) == 2 and not done.any()
    venv.close()
