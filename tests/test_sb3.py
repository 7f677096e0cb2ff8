"""stable-baselines3 contracts (needs the [train] extra): check_env, the VecEnv
protocol (terminal_observation, TimeLimit.truncated), VecMonitor/VecNormalize,
PPO training runs."""

from __future__ import annotations

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env as sb3_check_env  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: E402

from tightpack.envs import TightpackEnv  # noqa: E402
from tightpack.sb3 import TightpackSB3VecEnv, make_sb3_vec_env  # noqa: E402

from conftest import FAST  # noqa: E402

pytestmark = pytest.mark.train


def test_sb3_check_env_passes(env_id):
    env = TightpackEnv(env_id, **FAST)
    sb3_check_env(env, warn=True)


def test_vec_env_terminal_observation_and_time_limit(env_id):
    limit = 3
    venv = make_sb3_vec_env(env_id, num_envs=2, seed=5, max_episode_steps=limit, **FAST)
    single = TightpackEnv(env_id, max_episode_steps=limit, **FAST)
    obs = venv.reset()
    obs_s, _ = single.reset(seed=6)  # env 1 of the batch
    assert all(np.array_equal(obs[k][1], obs_s[k]) for k in obs_s)
    zero = np.zeros((2, *single.action_space.shape), dtype=np.float32)
    seen_end = False
    for _ in range(2 * limit):
        obs, rew, dones, infos = venv.step(zero)
        obs_s, r, term, trunc, _ = single.step(zero[1])
        assert rew[1] == np.float32(r)
        assert dones[1] == (term or trunc)
        if dones[1]:
            seen_end = True
            term_obs = infos[1]["terminal_observation"]
            assert all(np.array_equal(term_obs[k], obs_s[k]) for k in obs_s)
            assert infos[1]["TimeLimit.truncated"] == (trunc and not term)
            first, _ = single.reset()
            assert all(np.array_equal(obs[k][1], first[k]) for k in first)
        else:
            assert "terminal_observation" not in infos[1]
    assert seen_end


def test_vec_monitor_and_vec_normalize(env_id):
    venv = VecNormalize(
        VecMonitor(TightpackSB3VecEnv(env_id, num_envs=2, max_episode_steps=4, **FAST)),
        norm_obs_keys=["proprio", "object_dims", "target_slot", "task"],
    )
    venv.seed(0)
    obs = venv.reset()
    assert obs["depth"].dtype == np.uint8
    episodes = 0
    for _ in range(10):
        obs, rew, dones, infos = venv.step(np.zeros((2, *venv.action_space.shape), dtype=np.float32))
        assert np.isfinite(obs["proprio"]).all() and np.isfinite(rew).all()
        episodes += sum("episode" in i for i in infos)
    # VecMonitor reports each finished episode (limit 4 => at least 4 in 10 steps x 2 envs).
    assert episodes >= 4


PPO_IDS = [
    "tightpack/PackMotion-v0",
    # One PackPlace step is a whole pick-carry-place (about 0.1 s of CPU):
    # 8192 of them take minutes on two cores.
    pytest.param("tightpack/PackPlace-v0", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("env_id", PPO_IDS)
def test_ppo_runs_8192_steps(env_id, tmp_path):
    venv = VecMonitor(make_sb3_vec_env(env_id, num_envs=8, seed=0, max_episode_steps=64, **FAST))
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=128,
        batch_size=256,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [32, 32]},
    )
    model.learn(total_timesteps=8192)
    assert model.num_timesteps >= 8192
    path = tmp_path / "ppo.zip"
    model.save(path)
    loaded = PPO.load(path, device="cpu")
    obs = venv.reset()
    a, _ = loaded.predict(obs, deterministic=True)
    assert a.shape == (8, *venv.action_space.shape)
