"""``tightpack deploy --policy PATH.zip --env ID``: a stable-baselines3
policy of a deployable id (PackPlace-v0, PackResidual-v0,
PackPrimitive-v1, PackMotion-v0) on the emulated cell. Its observations come from the
cell's cameras; the report has the keys of ``tightpack evaluate`` plus
``deploy``, ``final_metrics`` and ``pipeline``; the same seed gives the same
episode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tightpack.cli import main
from tightpack.errors import ConfigError

pytest.importorskip("stable_baselines3")

CELL = str(Path(__file__).resolve().parents[1] / "config" / "cell.toml")
KW = {"scenario": {"count": 2}, "image_size": 40}
#: The deployable ids and their default step limits with two bars.
IDS = {
    "tightpack/PackPlace-v0": 4,
    "tightpack/PackResidual-v0": 12,
    "tightpack/PackPrimitive-v1": 32,
    "tightpack/PackMotion-v0": 20,
}
#: The ids with a scripted baseline in their action space.
SCRIPTED_IDS = sorted(set(IDS) - {"tightpack/PackMotion-v0"})


def _kwargs(env_id: str) -> dict:
    """The env options of the id's policy (PackMotion-v0: a short episode)."""
    kw = {"image_size": 40}
    if env_id == "tightpack/PackMotion-v0":
        kw["max_episode_steps"] = IDS[env_id]
    return kw


@pytest.fixture(scope="module", params=sorted(IDS))
def policy_zip(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """A PPO policy of the id after a few steps (two bars, 40 px)."""
    from stable_baselines3 import PPO

    from tightpack.sb3 import make_sb3_vec_env

    env_id = request.param
    venv = make_sb3_vec_env(env_id, num_envs=1, seed=0, **{**KW, **_kwargs(env_id)})
    model = PPO("MultiInputPolicy", venv, n_steps=4, batch_size=4, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=4)
    path = tmp_path_factory.mktemp("policy") / f"ppo_{env_id.split('/')[1].lower()}.zip"
    model.save(path)
    venv.close()
    return env_id, path


def _deploy(env_id: str, policy: Path | str, out: Path, *extra: str) -> dict:
    rc = main(
        [
            "deploy",
            "--cell",
            CELL,
            "--policy",
            str(policy),
            "--env",
            env_id,
            "--env-kwargs",
            json.dumps(_kwargs(env_id)),
            "--count",
            "2",
            "--emulate",
            "--json",
            str(out),
            "--quiet",
            *extra,
        ]
    )
    assert rc == 0
    return json.loads(out.read_text())


def test_sb3_policy_deploys_on_the_emulated_cell_with_the_evaluate_keys(policy_zip: tuple[str, Path], tmp_path: Path) -> None:
    from tightpack.train import evaluate

    env_id, path = policy_zip
    rep = _deploy(env_id, path, tmp_path / "a.json")
    ev = evaluate(env_id, str(path), episodes=1, num_envs=1, env_kwargs={**KW, **_kwargs(env_id)})
    assert set(rep) == set(ev) | {"deploy", "final_metrics", "pipeline"}
    assert set(rep["per_episode"][0]) == set(ev["per_episode"][0])
    assert rep["episodes"] == 1 and rep["env_id"] == env_id
    d = rep["deploy"][0]
    assert d["mode"] == "emulated" and d["ground_truth_metrics"] and d["fault"] is None
    assert d["motions"] > 0
    assert env_id in d["note"]
    assert 1 <= rep["mean_length"] <= IDS[env_id]  # the step limit of two objects
    # same seed, same episode (everything but the wall time)
    again = _deploy(env_id, path, tmp_path / "b.json")
    for r in (rep, again):
        r.pop("wall_time_s")
        for e in r["per_episode"]:
            e.pop("wall_time_s")
    assert again == rep
    # scored from the final capture, as eval scores an episode
    assert rep["per_episode"][0]["scored"] and rep["volumetric_error_pct"] is not None


def test_motion_has_no_scripted_baseline(tmp_path: Path) -> None:
    from tightpack.hardware.policy import deploy_policy_env

    with pytest.raises(ConfigError, match="no scripted policy"):
        deploy_policy_env("tightpack/PackMotion-v0", "scripted-v1", scenario_toml="count = 2\n", emulate=True)


@pytest.mark.parametrize("env_id", SCRIPTED_IDS)
def test_the_baseline_in_the_action_space_fills_the_bin(env_id: str, tmp_path: Path) -> None:
    """``scripted-v1`` with ``--env``: the id's scripted baseline from the
    cell's captures (ADAPTIVEPUSH's parameters, the zero residual, V1's
    primitive choice), placing bars."""
    rep = _deploy(env_id, "scripted-v1", tmp_path / "s.json")
    assert rep["slots_filled_mean"] >= 1.0
    assert rep["final_metrics"][0]["slots_filled"] >= 1
    assert rep["pipeline"][0]["transfers"] >= 1


def test_a_policy_for_other_observations_is_refused(policy_zip: tuple[str, Path], tmp_path: Path) -> None:
    from tightpack.hardware.policy import deploy_policy_env

    env_id, path = policy_zip
    with pytest.raises(ConfigError, match="image_size"):
        deploy_policy_env(env_id, str(path), scenario_toml="count = 2\n", emulate=True, env_kwargs={"image_size": 64})
    with pytest.raises(ConfigError, match="PackResidual-v0"):
        deploy_policy_env("tightpack/Nope-v0", str(path), emulate=True)
    # a policy of another id: its spaces differ from the deployed env's
    other = "tightpack/PackMotion-v0" if env_id != "tightpack/PackMotion-v0" else "tightpack/PackResidual-v0"
    with pytest.raises(ConfigError, match="policy"):
        deploy_policy_env(other, str(path), scenario_toml="count = 2\n", emulate=True, env_kwargs=_kwargs(other))
    # a zip without --env: a one-line error, exit status 2
    assert main(["deploy", "--cell", CELL, "--policy", str(path), "--emulate", "--quiet"]) == 2
