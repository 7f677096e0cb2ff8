"""``tightpack deploy --policy PATH.zip --env tightpack/PackPlace-v0``: a
stable-baselines3 policy on the emulated cell. Its observations come from
the cell's goal camera; the report has the keys of ``tightpack evaluate``
plus ``deploy``, ``final_metrics`` and ``pipeline``; the same seed gives the
same episode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tightpack.cli import main
from tightpack.errors import ConfigError

pytest.importorskip("stable_baselines3")

CELL = str(Path(__file__).resolve().parents[1] / "config" / "cell.toml")
ENV = "tightpack/PackPlace-v0"
KW = {"scenario": {"count": 2}, "image_size": 40}


@pytest.fixture(scope="module")
def policy_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A PPO policy after a few steps on PackPlace-v0 (two bars, 40 px)."""
    from stable_baselines3 import PPO

    from tightpack.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(ENV, num_envs=1, seed=0, **KW)
    model = PPO("MultiInputPolicy", venv, n_steps=4, batch_size=4, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=4)
    path = tmp_path_factory.mktemp("policy") / "ppo_place.zip"
    model.save(path)
    venv.close()
    return path


def _deploy(policy: Path | str, out: Path, *extra: str) -> dict:
    rc = main(
        [
            "deploy",
            "--cell",
            CELL,
            "--policy",
            str(policy),
            "--env",
            ENV,
            "--env-kwargs",
            json.dumps({"image_size": 40}),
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


def test_sb3_policy_deploys_on_the_emulated_cell_with_the_evaluate_keys(policy_zip: Path, tmp_path: Path) -> None:
    from tightpack.train import evaluate

    rep = _deploy(policy_zip, tmp_path / "a.json")
    ev = evaluate(ENV, str(policy_zip), episodes=1, num_envs=1, env_kwargs=KW)
    assert set(rep) == set(ev) | {"deploy", "final_metrics", "pipeline"}
    assert set(rep["per_episode"][0]) == set(ev["per_episode"][0])
    assert rep["episodes"] == 1 and rep["env_id"] == ENV
    d = rep["deploy"][0]
    assert d["mode"] == "emulated" and d["ground_truth_metrics"] and d["fault"] is None
    assert d["motions"] > 0
    assert 1 <= rep["mean_length"] <= 4  # the step limit of two objects
    # same seed, same episode (everything but the wall time)
    again = _deploy(policy_zip, tmp_path / "b.json")
    for r in (rep, again):
        r.pop("wall_time_s")
    assert again == rep


def test_the_baseline_in_the_action_space_fills_the_bin(tmp_path: Path) -> None:
    """``scripted-v1`` with ``--env``: ADAPTIVEPUSH's own parameters from
    the cell's goal capture, placing both bars."""
    rep = _deploy("scripted-v1", tmp_path / "s.json")
    assert rep["slots_filled_mean"] >= 1.0
    assert rep["final_metrics"][0]["slots_filled"] >= 1


def test_a_policy_for_other_observations_is_refused(policy_zip: Path, tmp_path: Path) -> None:
    from tightpack.hardware.policy import deploy_policy_env

    with pytest.raises(ConfigError, match="image_size"):
        deploy_policy_env(ENV, str(policy_zip), scenario_toml="count = 2\n", emulate=True, env_kwargs={"image_size": 64})
    with pytest.raises(ConfigError, match="PackPlace-v0"):
        deploy_policy_env("tightpack/PackMotion-v0", str(policy_zip), emulate=True)
    # a zip without --env: a one-line error, exit status 2
    assert main(["deploy", "--cell", CELL, "--policy", str(policy_zip), "--emulate", "--quiet"]) == 2
