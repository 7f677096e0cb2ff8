"""stable-baselines3 contracts (needs the [train] extra): check_env, the VecEnv
protocol (terminal_observation, TimeLimit.truncated), VecMonitor/VecNormalize,
PPO training runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env as sb3_check_env  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: E402

from tightpack.envs import TightpackEnv  # noqa: E402
from tightpack.sb3 import TightpackSB3VecEnv, make_sb3_vec_env  # noqa: E402

from conftest import EVENT_IDS, FAST  # noqa: E402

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


def make_ppo(venv, n_steps: int):
    return PPO(
        "MultiInputPolicy",
        venv,
        n_steps=n_steps,
        batch_size=min(256, n_steps * venv.num_envs),
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [32, 32]},
    )


# One step of the ids built on the scripted primitives is a whole pick,
# carry and placement (or topple, or correction). They train on
# config/cell-fast.toml (the default cell with the cameras at 320x240, which
# halves the perception cost) with two bars.
FAST_CELL = str(Path(__file__).resolve().parents[1] / "config" / "cell-fast.toml")


def ppo_options(env_id: str) -> dict:
    return dict(FAST, cell=FAST_CELL) if env_id in EVENT_IDS else dict(FAST)


#: The ids whose env step is one or more whole pipeline steps (PackPlace-v0:
#: a placement and the V2 pipeline's run to its next decision; PackResidual-v0:
#: a V1 step with its fine corrections; PackPrimitive-v1: one V1 decision and
#: the run to the next). 8192 PPO steps of each take 5-15 minutes on two
#: cores, most of CI's time (about 17 of its 43 minutes on 2026-12-23): the
#: default suite runs 4096 of them (four PPO updates, hundreds of
#: autoresets), the slow tier (TIGHTPACK_SLOW=1) the full 8192; PackMotion-v0
#: runs 8192 by default.
PIPELINE_STEP_IDS = frozenset({"tightpack/PackPlace-v0", "tightpack/PackResidual-v0", "tightpack/PackPrimitive-v1"})


def _ppo_cases():
    for env_id in ["tightpack/PackMotion-v0", *sorted(EVENT_IDS)]:
        if env_id in PIPELINE_STEP_IDS:
            yield pytest.param(env_id, 4096, id=f"{env_id}-4096")
            yield pytest.param(env_id, 8192, id=f"{env_id}-8192", marks=pytest.mark.slow)
        else:
            yield pytest.param(env_id, 8192, id=f"{env_id}-8192")


@pytest.mark.parametrize(("env_id", "total"), list(_ppo_cases()))
def test_ppo_trains_on_every_id(env_id, total, tmp_path):
    limit = 16 if env_id in EVENT_IDS else 64
    venv = VecMonitor(make_sb3_vec_env(env_id, num_envs=8, seed=0, max_episode_steps=limit, **ppo_options(env_id)))
    model = make_ppo(venv, 128)
    model.learn(total_timesteps=total)
    assert model.num_timesteps >= total
    # Episodes finished (same-step autoreset) and VecMonitor saw their returns.
    assert len(model.ep_info_buffer) >= 8
    assert all(np.isfinite(e["r"]) and e["l"] <= limit for e in model.ep_info_buffer)
    path = tmp_path / "ppo.zip"
    model.save(path)
    loaded = PPO.load(path, device="cpu")
    obs = venv.reset()
    a, _ = loaded.predict(obs, deterministic=True)
    assert a.shape == (8, *venv.action_space.shape)
    assert np.all(a >= venv.action_space.low) and np.all(a <= venv.action_space.high)  # predict clips to the Box


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_every_id_has_hyperparameters_the_algorithm_accepts(algo, env_id):
    from stable_baselines3 import SAC

    from tightpack.train import load_hyperparams

    from tightpack.cli import _default_hyperparams

    path = _default_hyperparams(algo)
    hp = load_hyperparams(path, env_id)
    assert hp["n_envs"] >= 1 and hp["total_timesteps"] > 0
    venv = make_sb3_vec_env(env_id, num_envs=2, seed=0, **dict(hp.get("env_kwargs", {}), **FAST))
    model_kw = dict(hp["model"])
    if algo == "sac":
        model_kw["buffer_size"] = 64  # the real buffers are gigabytes of images
    cls = PPO if algo == "ppo" else SAC
    model = cls(hp["policy"], venv, policy_kwargs=hp.get("policy_kwargs"), device="cpu", seed=0, **model_kw)
    for k, v in hp["model"].items():
        if k not in ("buffer_size", "learning_rate", "clip_range", "ent_coef", "train_freq"):
            assert getattr(model, k) == v, k
    obs = venv.reset()
    a, _ = model.predict(obs, deterministic=True)
    assert a.shape == (2, *venv.action_space.shape)


@pytest.mark.slow
def test_ppo_on_packplace_beats_random(tmp_path):
    """PPO trained briefly on PackPlace-v0 (2 soap bars) beats uniformly
    random placement parameters in mean return over 16 fixed seeds."""
    from tightpack.train import evaluate

    place = "tightpack/PackPlace-v0"
    venv = VecMonitor(make_sb3_vec_env(place, num_envs=8, seed=0, **FAST))
    model = make_ppo(venv, 64)
    model.learn(total_timesteps=1024)
    path = tmp_path / "ppo_place.zip"
    model.save(path)
    kw = dict(episodes=16, seed=1000, num_envs=8, env_kwargs=FAST)
    learned = evaluate(place, str(path), **kw)
    random = evaluate(place, "random", **kw)
    print(
        f"PPO mean return {learned['mean_return']:.3f} (slots {learned['slots_filled_mean']:.2f}), "
        f"random {random['mean_return']:.3f} (slots {random['slots_filled_mean']:.2f})"
    )
    assert learned["episodes"] == random["episodes"] == 16
    assert learned["mean_return"] > random["mean_return"]


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_default_hyperparameters_ship_with_the_package(algo, tmp_path, monkeypatch):
    """`tightpack train` outside the checkout finds its defaults in the
    package (not in the working directory), and they are the files that
    policies/hyperparams links to."""
    import tightpack
    from tightpack.cli import _default_hyperparams

    monkeypatch.chdir(tmp_path)
    p = _default_hyperparams(algo)
    assert p.is_file() and Path(tightpack.__file__).parent in p.resolve().parents
    tree = Path(__file__).resolve().parents[1] / "policies" / "hyperparams" / f"{algo}.yaml"
    assert tree.read_bytes() == p.read_bytes()
