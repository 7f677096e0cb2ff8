"""Issue 15, several goal bins: a heterogeneous pile sorted into separate
boxes (Sec. VI-D) through the Python front ends: ``tightpack eval --cell
--scenario`` scores both boxes, the pipeline-level env ids observe a depth
channel per goal camera (PackMotion-v0's workspace grows to cover the second
box), and what cannot take such a cell (deploy) says so."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tightpack
from tightpack import cli

ROOT = Path(__file__).resolve().parent.parent
CELL = str(ROOT / "config" / "cell-two-goal-bins.toml")
SORTED = ROOT / "config" / "scenarios" / "sorted-soap-toothpaste.toml"
SCENARIO = {
    "mixed": [
        {"object": "soap", "count": 4, "goal_bin": 0},
        {"object": "toothpaste", "count": 3, "goal_bin": 1},
    ]
}


def test_eval_scores_every_slot_of_both_boxes(tmp_path):
    out = tmp_path / "sorted.json"
    rec = tmp_path / "rec"
    rc = cli.main(
        [
            "eval", "--policy", "v1", "--cell", CELL, "--scenario", str(SORTED),
            "--episodes", "1", "--seed", "4001", "--noise", "low", "--threads", "1",
            "--json", str(out), "--per-episode", "--quiet", "--record", str(rec),
        ]
    )  # fmt: skip
    assert rc == 0
    # the recording has the second box's camera and replays bit for bit
    (mcap,) = sorted(rec.glob("v1/*.mcap"))
    assert "/camera/goal1/depth" in tightpack._core.recording_summary(str(mcap))
    assert cli.main(["replay", "--verify", str(mcap)]) == 0
    rep = json.loads(out.read_text())
    (ep,) = rep["per_episode"]
    # every slot of both boxes filled on this pile (Eq. 1 at 1 cm: each
    # product in its own box), every object inside a goal bin
    assert ep["slots_filled_rate"] == 1.0, rep["failures"]
    assert ep["transfer_success_rate"] == 1.0


@pytest.mark.parametrize(
    ("env_id", "channels"),
    [("tightpack/PackPlace-v0", 2), ("tightpack/PackResidual-v0", 3)],
)
def test_env_ids_observe_each_goal_camera(env_id, channels):
    env = gym.make(env_id, cell=CELL, scenario=SCENARIO, image_size=16, noise="low")
    try:
        assert env.observation_space["depth"].shape == (channels, 16, 16)
        obs, _ = env.reset(seed=4001)
        assert obs["depth"].shape == (channels, 16, 16)
        assert env.observation_space.contains(obs)
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert np.isfinite(r) and env.observation_space.contains(obs)
        # the last channel is the second box's camera: it sees that box
        assert obs["depth"][-1].any()
    finally:
        env.close()


def _drive_tool_to(env: gym.Env, xy: np.ndarray, steps: int = 60) -> np.ndarray:
    """Command PackMotion-v0's tool towards ``xy`` (world m) at its height;
    where it got (``proprio``'s tool x, y)."""
    obs, _ = env.reset(seed=4001)
    for _ in range(steps):
        a = np.zeros(env.action_space.shape, np.float32)
        a[:2] = np.clip((xy - obs["proprio"][:2]) / 0.05, -1.0, 1.0)
        obs, r, term, trunc, _ = env.step(a)
        assert np.isfinite(r) and env.observation_space.contains(obs)
    return obs["proprio"][:2].astype(float)


def test_packmotion_observes_and_reaches_the_second_box():
    import tomllib

    extra = tomllib.loads(Path(CELL).read_text())["extra_goal_bins"][0]["bin"]
    # over the second box's far half: 6 cm beyond its centre, away from B_goal
    far = np.array(extra["pose"]["xyz_m"][:2]) - np.array([0.0, 0.06])
    env = gym.make("tightpack/PackMotion-v0", cell=CELL, scenario=SCENARIO, image_size=16)
    base = gym.make("tightpack/PackMotion-v0", image_size=16)
    try:
        assert env.observation_space["depth"].shape == (3, 16, 16)
        obs, _ = env.reset(seed=4001)
        assert obs["depth"][2].any(), "the third channel is the second box's camera"
        # its workspace covers the second box: the tool gets there
        assert np.linalg.norm(_drive_tool_to(env, far) - far) < 0.01
        # the paper's cell keeps the constant workspace: y stops near -0.40
        # (the velocity is zeroed once past it: about a step's travel beyond)
        y = _drive_tool_to(base, far)[1]
        assert -0.46 < y < -0.39, y
    finally:
        env.close()
        base.close()
