"""Random bad actions from Python (issue 17): wrong shapes, dtypes, Python
containers, non-finite and out-of-range values, for a single env and a
vector env of every id.

Contract: each one raises ``ActionError`` (a ``TightpackError``; never a
``PanicException``, never a crash), and the env is untouched: after the
whole stream of rejected actions it steps exactly like a twin that never saw
them. ``TIGHTPACK_FUZZ_CASES`` sets the cases per env (default 300 for the
control-rate id, 60 for the primitive-level ones; a rejected action costs
no simulation, so the long run is cheap).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from tightpack.envs import TightpackEnv, TightpackVectorEnv
from tightpack.errors import ActionError

from conftest import EVENT_IDS, FAST

DTYPES = [np.float16, np.float64, np.int8, np.int32, np.int64, np.uint8, np.uint64, np.bool_, np.complex64]
SPECIAL = [np.nan, np.inf, -np.inf, 1e30, -1e30, 3.0e38, 7.0, -7.0]


def _cases(env_id: str) -> int:
    n = os.environ.get("TIGHTPACK_FUZZ_CASES")
    if n:
        return int(n)
    return 60 if env_id in EVENT_IDS else 300


def bad_action(rng: np.random.Generator, shape: tuple[int, ...], low: np.ndarray, high: np.ndarray):
    """One action that must be rejected: the right shape with a non-finite
    or out-of-range component, a wrong shape, a wrong dtype, or something
    that is not an array of numbers."""
    good = rng.uniform(low, high).astype(np.float32)
    kind = int(rng.integers(0, 7))
    if kind == 0:  # one or more components non-finite or out of range
        a = good.copy().reshape(-1)
        for i in rng.choice(a.size, size=int(rng.integers(1, a.size + 1)), replace=False):
            a[i] = np.float32(SPECIAL[int(rng.integers(0, len(SPECIAL)))])
        # make sure at least one component is outside [low, high] or non-finite
        lo, hi = low.reshape(-1), high.reshape(-1)
        if np.all(np.isfinite(a) & (a >= lo) & (a <= hi)):
            a[0] = np.nan
        return a.reshape(shape)
    if kind == 1:  # wrong shape: fewer, more, batched, transposed, scalar
        choices = [
            good.reshape(-1)[:-1],
            np.concatenate([good.reshape(-1), good.reshape(-1)[:1]]),
            good[None, ...],
            good.reshape(-1)[:, None] if good.ndim == 1 else good.T,
            np.float32(0.0),
            np.zeros((0,), dtype=np.float32),
        ]
        c = choices[int(rng.integers(0, len(choices)))]
        if np.shape(c) == shape:
            c = good.reshape(-1)[:-1]
        return c
    if kind == 2:  # wrong dtype, right shape
        dt = DTYPES[int(rng.integers(0, len(DTYPES)))]
        if dt is np.float64 or dt is np.float16:
            # a float of another width is rejected only when the value is
            # bad: give it a bad value so the case is a rejection either way
            a = good.astype(dt)
            a.reshape(-1)[0] = np.nan
            return a
        return np.zeros(shape, dtype=dt)
    if kind == 3:  # Python containers of the wrong things
        return [["x"] * good.size, None, {"a": 1}, (1, "y"), [None] * good.size, b"bytes"][int(rng.integers(0, 6))]
    if kind == 4:  # non-contiguous view with a NaN
        big = np.repeat(good.reshape(-1), 2).astype(np.float32)
        view = big[::2]
        view[-1] = np.nan
        return view.reshape(shape)
    if kind == 5:  # object array
        return np.array([object()] * good.size, dtype=object).reshape(shape)
    # random bytes reinterpreted as float32: mostly huge or NaN; keep only
    # ones with a bad component
    raw = rng.integers(0, 2**32, size=good.size, dtype=np.uint64).astype(np.uint32).view(np.float32)
    if np.all(np.isfinite(raw) & (raw >= low.reshape(-1)) & (raw <= high.reshape(-1))):
        raw[0] = np.inf
    return raw.reshape(shape)


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_random_bad_actions_are_action_errors_and_change_nothing(env_id):
    env, twin = TightpackEnv(env_id, **FAST), TightpackEnv(env_id, **FAST)
    env.reset(seed=5)
    twin.reset(seed=5)
    space = env.action_space
    rng = np.random.default_rng(17)
    n = _cases(env_id)
    for _ in range(n):
        a = bad_action(rng, space.shape, space.low, space.high)
        with pytest.raises(ActionError):
            env.step(a)
    good = ((space.low + space.high) / 2).astype(np.float32)
    o1, r1, t1, tr1, _ = env.step(good)
    o2, r2, t2, tr2, _ = twin.step(good)
    assert _equal(o1, o2) and r1 == r2 and t1 == t2 and tr1 == tr2
    for v in o1.values() if isinstance(o1, dict) else [o1]:
        assert np.all(np.isfinite(np.asarray(v, dtype=np.float64)))


def test_random_bad_batches_name_an_env_and_change_nothing(env_id):
    venv = TightpackVectorEnv(env_id, num_envs=3, **FAST)
    twin = TightpackVectorEnv(env_id, num_envs=3, **FAST)
    venv.reset(seed=6)
    twin.reset(seed=6)
    single = venv.single_action_space
    rng = np.random.default_rng(18)
    mid = ((single.low + single.high) / 2).astype(np.float32)
    for _ in range(_cases(env_id) // 3):
        batch = np.tile(mid, (3, 1)).astype(np.float32)
        k = int(rng.integers(0, 3))
        bad = bad_action(rng, single.shape, single.low, single.high)
        if isinstance(bad, np.ndarray) and bad.shape == single.shape and np.issubdtype(bad.dtype, np.floating):
            batch[k] = bad.astype(np.float32)  # one bad env in a well-formed batch
            with pytest.raises(ActionError, match=f"env {k}"):
                venv.step(batch)
        else:
            with pytest.raises(ActionError):
                venv.step(bad)  # a malformed batch
    batch = np.tile(mid, (3, 1)).astype(np.float32)
    o1, r1, t1, tr1, _ = venv.step(batch)
    o2, r2, t2, tr2, _ = twin.step(batch)
    assert _equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(t1, t2) and np.array_equal(tr1, tr2)
