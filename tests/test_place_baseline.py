"""The scripted baselines in the action spaces of the primitive-level ids
(`tightpack evaluate --policy scripted-v1`): the V1 pipeline's decisions
expressed as actions beat uniformly random actions over fixed seeds; asking
for them changes nothing; PackResidual's baseline is the zero residual; ids
without a baseline say so."""

from __future__ import annotations

import numpy as np
import pytest

from tightpack import _core
from tightpack.envs import TightpackVectorEnv
from tightpack.errors import ConfigError, NotFoundError
from tightpack.train import evaluate

from conftest import FAST

PLACE = "tightpack/PackPlace-v0"
PRIMITIVE = "tightpack/PackPrimitive-v1"
RESIDUAL = "tightpack/PackResidual-v0"
WITH_BASELINE = [PLACE, PRIMITIVE, RESIDUAL]


@pytest.mark.parametrize("env_id", [PLACE, PRIMITIVE])
def test_scripted_baseline_beats_random(env_id):
    kw = dict(episodes=6, seed=0, num_envs=6, env_kwargs=FAST)
    scripted = evaluate(env_id, "scripted-v1", **kw)
    random = evaluate(env_id, "random", **kw)
    assert scripted["episodes"] == random["episodes"] == 6
    assert scripted["mean_return"] > random["mean_return"]
    assert scripted["slots_filled_mean"] > random["slots_filled_mean"]
    assert scripted["slot_error_mm_mean"] < random["slot_error_mm_mean"]
    # The full pipeline's decisions fill most slots (2 soap bars, low noise).
    assert scripted["slots_filled_mean"] >= 1.5


@pytest.mark.parametrize("env_id", WITH_BASELINE)
def test_baseline_actions_are_in_the_action_box_and_change_nothing(env_id):
    a = TightpackVectorEnv(env_id, num_envs=2, **FAST)
    b = TightpackVectorEnv(env_id, num_envs=2, **FAST)
    a.reset(seed=3)
    b.reset(seed=3)
    acts = a._core.batch.baseline_actions()
    dim = a.single_action_space.shape[0]
    assert acts.shape == (2, dim) and acts.dtype == np.float32
    assert np.all(acts >= -1.0) and np.all(acts <= 1.0)
    # Asking for the baseline does not change what the env does next.
    oa = a.step(acts)[0]
    ob = b.step(acts)[0]
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)


def test_residual_baseline_is_the_zero_residual():
    venv = TightpackVectorEnv(RESIDUAL, num_envs=2, **FAST)
    venv.reset(seed=0)
    assert np.array_equal(venv._core.batch.baseline_actions(), np.zeros((2, 8), dtype=np.float32))


def test_primitive_episodes_start_at_a_pick_decision_of_the_first_candidate():
    venv = TightpackVectorEnv(PRIMITIVE, num_envs=4, **FAST)
    obs, _ = venv.reset(seed=0)
    acts = venv._core.batch.baseline_actions()
    # The first decision of every episode is which object to pick.
    assert np.array_equal(obs["decision"][:, :4], np.tile([1, 0, 0, 0], (4, 1)).astype(np.float32))
    rows = obs["candidates"].reshape(4, 8, 5)
    k = rows[:, :, 4].sum(axis=1)
    assert np.all(k >= 1)
    # The scripted action picks the pipeline's first candidate: index 0 of k.
    np.testing.assert_allclose(acts[:, 0], 1.0 / k - 1.0, rtol=0, atol=1e-6)
    # candidate rows: top-face centres over the source bin, in use flags set
    assert np.all(rows[:, 0, 2] > 0.0)


def test_scripted_and_scripted_v1_are_the_same_policy():
    kw = dict(episodes=2, seed=4, num_envs=2, env_kwargs=FAST)
    a = evaluate(PLACE, "scripted", **kw)
    b = evaluate(PLACE, "scripted-v1", **kw)
    strip = lambda r: [{k: v for k, v in e.items() if k != "wall_time_s"} for e in r["per_episode"]]  # noqa: E731
    assert strip(a) == strip(b)
    with pytest.raises(ConfigError, match="scripted-v1"):
        evaluate(PLACE, "scripted-v9", **kw)


def test_ids_without_a_baseline_raise_not_found():
    batch = _core.Batch("tightpack/PackMotion-v0", 1, 1, '{"scenario": {"count": 2}, "image_size": 40}')
    with pytest.raises(NotFoundError, match="baseline"):
        batch.baseline_actions()
