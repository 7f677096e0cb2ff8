"""PackPlace-v0's action space matters: the scripted ADAPTIVEPUSH baseline,
acting in that very space, beats uniformly random placement parameters over
fixed seeds; ids without a baseline say so."""

from __future__ import annotations

import pytest

from tightpack import _core
from tightpack.errors import NotFoundError
from tightpack.train import evaluate

from conftest import FAST

PLACE = "tightpack/PackPlace-v0"


def test_scripted_baseline_beats_random_on_packplace():
    kw = dict(episodes=6, seed=0, num_envs=6, env_kwargs=FAST)
    scripted = evaluate(PLACE, "scripted", **kw)
    random = evaluate(PLACE, "random", **kw)
    assert scripted["episodes"] == random["episodes"] == 6
    assert scripted["mean_return"] > random["mean_return"]
    assert scripted["slot_error_mm_mean"] < random["slot_error_mm_mean"]


def test_baseline_actions_are_in_the_action_box_and_change_nothing():
    import numpy as np

    from tightpack.envs import TightpackVectorEnv

    a = TightpackVectorEnv(PLACE, num_envs=2, **FAST)
    b = TightpackVectorEnv(PLACE, num_envs=2, **FAST)
    a.reset(seed=3)
    b.reset(seed=3)
    acts = a._core.batch.baseline_actions()
    assert acts.shape == (2, 6) and acts.dtype == np.float32
    assert np.all(acts >= -1.0) and np.all(acts <= 1.0)
    # Asking for the baseline does not change what the env does next.
    oa = a.step(acts)[0]
    ob = b.step(acts)[0]
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)


def test_ids_without_a_baseline_raise_not_found():
    batch = _core.Batch("tightpack/PackMotion-v0", 1, 1, '{"scenario": {"count": 2}, "image_size": 40}')
    with pytest.raises(NotFoundError, match="baseline"):
        batch.baseline_actions()
