"""One evaluation for pipelines and env policies (``tightpack eval``, issue
18): the same keys for both, the same numbers where the policy is the
pipeline (PackResidual-v0's zero residual is V1 bit for bit), episode ``k``
on the pile of seed ``seed + k`` whatever the worker count, and clear errors
for a policy that does not exist."""

from __future__ import annotations

import json

import pytest

from tightpack import evaluation as E
from tightpack.cli import main
from tightpack.errors import ConfigError

RESIDUAL = "tightpack/PackResidual-v0"
PLACE = "tightpack/PackPlace-v0"
COMPARED = ("slots_filled_rate", "transfer_success_rate", "volumetric_error_pct", "adi_mm_mean",
            "recall_5mm", "recall_10mm", "recall_20mm", "corrections_per_bin", "push_mm_per_placement",
            "damage_contacts_per_bin", "drops_per_bin")


def test_the_zero_residual_and_the_pipeline_stand_on_one_table(tmp_path):
    """On the task users run (9 bars, default cell, low noise), the env
    policy and the pipeline report the same numbers under the same keys."""
    pipe = tmp_path / "v1.json"
    env = tmp_path / "residual.json"
    assert main(["eval", "--policy", "v1", "--episodes", "1", "--seed", "41", "--quiet", "--json", str(pipe)]) == 0
    assert main(["eval", "--env", RESIDUAL, "--policy", "scripted-v1", "--episodes", "1", "--seed", "41",
                 "--env-kwargs", '{"image_size": 16}', "--quiet", "--json", str(env)]) == 0
    a, b = json.loads(pipe.read_text()), json.loads(env.read_text())
    assert set(E.PAPER_KEYS) <= set(a) and set(E.PAPER_KEYS) <= set(b)
    for k in COMPARED:
        assert a[k] == b[k], (k, a[k], b[k])
    assert a["pose_recall"] == b["pose_recall"]
    assert a["slots_filled_rate"] >= 8 / 9  # the 9-bar task is solved
    # TIGHTPUSHPLACE pushes every placement: two stages of a few cm at most
    # (ADAPTIVEPUSH's pushes are bounded by its 8 cm offset)
    assert 1.0 < a["push_mm_per_placement"] < 160.0
    assert a["noise"] == b["noise"] == "low"


def test_episodes_follow_their_seeds_not_the_workers():
    kw = dict(episodes=3, seed=7, env_kwargs={"scenario": {"count": 2}, "image_size": 16})
    one = E.run_env_episodes(PLACE, "scripted-v1", workers=1, **kw)
    two = E.run_env_episodes(PLACE, "scripted-v1", workers=2, **kw)
    drop = ("wall_time_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in one] == \
        [{k: v for k, v in r.items() if k not in drop} for r in two]
    assert [r["seed"] for r in one] == [7, 8, 9]
    assert all(r["scored"] for r in one)
    # a different seed gives a different pile
    other = E.run_env_episodes(PLACE, "scripted-v1", workers=1, **{**kw, "seed": 8})
    assert [r["return"] for r in other[:2]] == [r["return"] for r in one[1:]]
    assert other[2]["return"] != one[2]["return"] or other[2]["volumetric_error_pct"] != one[2]["volumetric_error_pct"]


def test_summary_has_means_and_intervals_over_episodes():
    recs = [{**{k: None for k in E.PAPER_KEYS}, "slots_filled_rate": v, "recall_5mm": v,
             "recall_10mm": 1.0, "recall_20mm": 1.0, "wall_time_s": 1.0, "return": v, "length": 3}
            for v in (0.5, 1.0, 1.0, 0.5)]
    s = E.summarize(recs, policy="p", env_id=None, noise="low", seed=0)
    assert s["episodes"] == 4 and s["slots_filled_rate"] == 0.75
    lo, hi = s["intervals"]["slots_filled_rate"]
    half = 1.96 * 0.28867513459481287 / 2.0  # sample sd of (0.5, 1, 1, 0.5) over sqrt(4)
    assert lo == pytest.approx(0.75 - half) and hi == pytest.approx(0.75 + half)
    assert s["volumetric_error_pct"] is None and "volumetric_error_pct" not in s["intervals"]
    assert s["pose_recall"] == {"5": 0.75, "10": 1.0, "20": 1.0}
    assert E.interval95([2.0]) == [2.0, 2.0]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["eval", "--env", RESIDUAL, "--policy", "no-such-policy"], "not one of"),
        (["eval", "--env", RESIDUAL, "--policy", "v1"], "is a pipeline"),
        (["eval", "--policy", "scripted-v1"], "pass --env"),
        (["eval", "--pipeline", "v1", "--policy", "v2"], "give one"),
    ],
)
def test_a_policy_that_does_not_exist_is_a_clear_error(argv, message, capsys):
    assert main([*argv, "--episodes", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "ConfigError" in err and message in err, err


def test_the_library_call_raises_the_error():
    with pytest.raises(ConfigError, match="not one of"):
        E.evaluate("nonsense", env_id=RESIDUAL, episodes=1)


def test_a_model_sees_the_normalization_it_was_trained_with(tmp_path):
    """The VecNormalize statistics saved beside a model (tightpack train's
    run folder) are found from the model's path (also from best/) and
    applied frozen, exactly as VecNormalize itself normalizes."""
    pytest.importorskip("stable_baselines3")
    import numpy as np
    from stable_baselines3.common.vec_env import VecNormalize

    from tightpack.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(PLACE, num_envs=2, seed=0, scenario={"count": 2}, image_size=16)
    vn = VecNormalize(venv, norm_obs_keys=["proprio", "target_slot"], norm_reward=False)
    obs = vn.reset()
    for _ in range(2):
        obs, *_ = vn.step(np.zeros((2, *venv.action_space.shape), dtype=np.float32))
    vn.save(str(tmp_path / "vecnormalize.pkl"))
    (tmp_path / "best").mkdir()
    raw = vn.get_original_obs()
    vn.training = False
    want = vn.normalize_obs(raw)
    for model in (tmp_path / "final_model.zip", tmp_path / "best" / "best_model.zip"):
        norm = E.load_normalizer(model)
        assert norm is not None
        got = norm(raw)
        for k in want:
            np.testing.assert_array_equal(got[k], want[k])
    assert not np.array_equal(want["proprio"], raw["proprio"])
    assert E.load_normalizer(tmp_path / "elsewhere" / "x" / "m.zip") is None
    vn.close()
