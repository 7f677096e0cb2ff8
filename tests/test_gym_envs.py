"""gymnasium contracts of every env id: check_env, make_vec, SAME_STEP
autoreset, determinism across batch sizes and thread counts, action errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import tightpack
from tightpack.envs import TightpackEnv, TightpackVectorEnv
from tightpack.errors import ActionError, TightpackError

from conftest import EVENT_IDS, FAST, n_steps


def equal_obs(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def action_stream(space: gym.spaces.Box, n_steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, size=(n_steps, *space.shape)).astype(np.float32)


def test_check_env_passes(env_id):
    env = gym.make(env_id, render_mode="rgb_array", **FAST)
    check_env(env.unwrapped)
    env.close()


def test_default_options_observation_in_space(env_id):
    env = TightpackEnv(env_id)
    obs, info = env.reset(seed=3)
    assert obs in env.observation_space
    assert obs["depth"].dtype == np.uint8 and obs["depth"].shape[1:] == (64, 64)
    assert all(np.isfinite(v).all() for v in obs.values())
    assert all(k.startswith("reward/") or k in info for k in env._core.info_keys)


def test_float32_images_are_metres(env_id):
    env = TightpackEnv(env_id, image_dtype="float32", **FAST)
    obs, _ = env.reset(seed=0)
    d = obs["depth"]
    assert d.dtype == np.float32 and obs in env.observation_space
    valid = d[d > 0]
    # The cameras hang 0.65 m above the floor (config/cell.toml): depths of
    # the bins' contents lie between 0.4 and 0.8 m.
    assert valid.size > 0.5 * d.size
    assert 0.4 < float(np.median(valid)) < 0.8


def test_make_vec_builds_the_native_vector_env(env_id):
    venv = gym.make_vec(env_id, num_envs=3, **FAST)
    assert isinstance(venv.unwrapped, TightpackVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=1)
    assert obs in venv.observation_space
    assert venv.num_envs == 3
    actions = venv.action_space.sample()
    obs, rew, term, trunc, info = venv.step(actions)
    assert rew.shape == (3,) and rew.dtype == np.float32
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert obs in venv.observation_space
    for k in venv.unwrapped._core.info_keys:
        assert info[k].shape == (3,)
    venv.close()


def test_reward_is_the_sum_of_its_terms(env_id):
    env = TightpackEnv(env_id, **FAST)
    env.reset(seed=5)
    keys = env._core.info_keys
    terms_keys = [k for k in keys if k.startswith("reward/")]
    # Terms first, then statistics; every id reports the metric-based terms.
    assert keys[: len(terms_keys)] == terms_keys
    assert {"reward/slot_progress", "reward/success", "reward/damage", "reward/failure"} <= set(terms_keys)
    assert {"slots_filled", "slot_error_m", "success"} <= set(keys)
    for a in action_stream(env.action_space, n_steps(env_id, 10, 4), 0):
        _, r, term, trunc, info = env.step(a)
        terms = sum(v for k, v in info.items() if k.startswith("reward/"))
        assert r == pytest.approx(terms, rel=1e-5, abs=1e-6)
        if term or trunc:
            break


def test_same_step_autoreset_contract(env_id):
    """The terminal observation is the finished episode's last one, and the
    returned observation is the next episode's first (compared with a single
    env run on the same seed stream)."""
    limit = 4
    venv = TightpackVectorEnv(env_id, num_envs=2, max_episode_steps=limit, **FAST)
    single = TightpackEnv(env_id, max_episode_steps=limit, **FAST)
    obs_v, _ = venv.reset(seed=11)
    obs_s, _ = single.reset(seed=12)  # env 1 of the batch runs seed 11 + 1
    assert equal_obs({k: v[1] for k, v in obs_v.items()}, obs_s)
    acts = action_stream(venv.single_action_space, 2 * limit, 1)
    ended = 0
    for a in acts:
        obs_v, rew, term, trunc, info = venv.step(np.stack([a, a]))
        obs_s, r_s, t_s, tr_s, info_s = single.step(a)
        assert rew[1] == np.float32(r_s) and term[1] == t_s and trunc[1] == tr_s
        if term[1] or trunc[1]:
            ended += 1
            assert info["_final_obs"][1] and info["_final_info"][1]
            assert equal_obs(info["final_obs"][1], obs_s)
            for k, v in info_s.items():
                assert info["final_info"][k][1] == v
            first, _ = single.reset()  # next episode of the same stream
            assert equal_obs({k: v[1] for k, v in obs_v.items()}, first)
            # The new episode's info: no reward yet.
            assert all(info[k][1] == 0.0 for k in info_s if k.startswith("reward/"))
        else:
            assert equal_obs({k: v[1] for k, v in obs_v.items()}, obs_s)
    assert ended >= 2


def rollout(env_id: str, n: int, threads: int, seed: int, steps: int):
    venv = TightpackVectorEnv(env_id, num_envs=n, num_threads=threads, max_episode_steps=6, **FAST)
    obs, _ = venv.reset(seed=seed)
    trace = [obs]
    acts = action_stream(venv.single_action_space, steps, 7)
    for a in acts:
        obs, rew, term, trunc, _ = venv.step(np.tile(a, (n, 1)))
        trace.append({**obs, "rew": rew, "term": term, "trunc": trunc})
    venv.close()
    return trace


def column(trace, i):
    return [{k: v[i] for k, v in row.items()} for row in trace]


def test_determinism_across_batch_sizes_and_thread_counts(env_id):
    steps = n_steps(env_id, 8, 3)
    big = rollout(env_id, 8, 2, 100, steps)
    big4 = rollout(env_id, 8, 4, 100, steps)
    for a, b in zip(big, big4):
        assert equal_obs(a, b)
    for i in (0, 5):
        one = rollout(env_id, 1, 1, 100 + i, steps)
        for a, b in zip(column(big, i), column(one, 0)):
            assert equal_obs(a, b)


def test_different_seeds_differ(env_id):
    a = rollout(env_id, 1, 1, 0, 2)
    b = rollout(env_id, 1, 1, 1, 2)
    assert not all(equal_obs(x, y) for x, y in zip(a, b))
    venv = TightpackVectorEnv(env_id, num_envs=2, **FAST)
    obs, _ = venv.reset(seed=4)
    assert not np.array_equal(obs["depth"][0], obs["depth"][1])


def test_unseeded_reset_moves_to_the_next_episode(env_id):
    env = TightpackEnv(env_id, **FAST)
    first, _ = env.reset(seed=9)
    second, _ = env.reset()
    again, _ = env.reset(seed=9)
    assert equal_obs(first, again)
    assert not equal_obs(first, second)


BAD_ACTIONS = [
    ("nan", lambda a: np.where(np.arange(a.size) == 1, np.nan, a).astype(np.float32), "not finite"),
    ("inf", lambda a: np.full_like(a, np.inf), "not finite"),
    ("shape", lambda a: a[:-1], "shape"),
    ("batched shape", lambda a: a[None, :], "shape"),
    ("int dtype", lambda a: np.zeros(a.shape, dtype=np.int64), "dtype"),
    ("bool dtype", lambda a: np.zeros(a.shape, dtype=bool), "dtype"),
    ("strings", lambda a: ["x"] * a.size, "dtype"),
    ("out of range", lambda a: np.where(np.arange(a.size) == 0, 7.0, a).astype(np.float32), "out of range"),
]


@pytest.mark.parametrize("case, make_bad, message", BAD_ACTIONS, ids=[c[0] for c in BAD_ACTIONS])
def test_bad_actions_raise_action_error_and_the_env_keeps_working(env_id, case, make_bad, message):
    env = TightpackEnv(env_id, **FAST)
    ref = TightpackEnv(env_id, **FAST)
    env.reset(seed=21)
    ref.reset(seed=21)
    acts = action_stream(env.action_space, 3, 2)

    def lockstep(a):
        o1, r1, t1, tr1, _ = env.step(a)
        o2, r2, t2, tr2, _ = ref.step(a)
        assert equal_obs(o1, o2) and r1 == r2 and t1 == t2 and tr1 == tr2
        if t1 or tr1:  # both ended: start their next episodes
            assert equal_obs(env.reset()[0], ref.reset()[0])

    lockstep(acts[0])
    with pytest.raises(ActionError, match=message):
        env.step(make_bad(acts[1]))
    # Nothing moved: the next steps equal those of an env that never saw it.
    for a in acts[1 : n_steps(env_id, 3, 2)]:
        lockstep(a)


def test_out_of_range_error_names_the_component(env_id):
    env = TightpackEnv(env_id, **FAST)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    a[-1] = 3.0
    name = env._core.spec["action_names"][-1]
    with pytest.raises(ActionError, match=f"`{name}`"):
        env.step(a)


def test_vector_env_bad_action_names_the_env(env_id):
    venv = TightpackVectorEnv(env_id, num_envs=3, **FAST)
    venv.reset(seed=0)
    a = np.zeros(venv.action_space.shape, dtype=np.float32)
    a[2, 0] = np.nan
    with pytest.raises(ActionError, match="env 2"):
        venv.step(a)
    venv.step(np.zeros(venv.action_space.shape, dtype=np.float32))


def test_step_before_reset_is_an_error(env_id):
    env = TightpackEnv(env_id, **FAST)
    with pytest.raises(TightpackError, match="reset"):
        env.step(env.action_space.sample())


def test_step_limit_truncates(env_id):
    # Four objects: a primitive-level id cannot finish them in three steps.
    env = TightpackEnv(env_id, max_episode_steps=3, **{**FAST, "scenario": {"count": 4}})
    env.reset(seed=2)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for t in range(1, 4):
        # The scripted baseline where there is one (it avoids damage), else zeros.
        a = env._core.batch.baseline_actions()[0] if env_id in EVENT_IDS else zero
        _, _, term, trunc, _ = env.step(a)
        if term:
            pytest.skip("episode terminated before the limit (damage or success)")
        assert trunc == (t == 3)
    with pytest.raises(TightpackError, match="reset"):
        env.step(zero)


def test_render_rgb_array_is_a_readable_image(env_id):
    env = gym.make(env_id, render_mode="rgb_array", **FAST)
    env.reset(seed=0)
    img = env.render()
    h, w, c = env.unwrapped._core.spec["render_shape"]
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    # Shaded, not flat: many distinct colours, and mid-range brightness.
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    assert 30 < img.mean() < 220
    venv = TightpackVectorEnv(env_id, num_envs=2, render_mode="rgb_array", **FAST)
    venv.reset(seed=0)
    imgs = venv.render()
    assert len(imgs) == 2 and imgs[0].shape == (h, w, 3)


def test_all_ids_listed():
    assert set(tightpack.ENV_IDS) == {
        "tightpack/PackMotion-v0",
        "tightpack/PackPlace-v0",
        "tightpack/PackPrimitive-v1",
        "tightpack/PackResidual-v0",
    }
    for env_id in tightpack.ENV_IDS:
        assert env_id in gym.registry


def test_bench_covers_ids_sizes_and_thread_counts():
    from tightpack.bench import bench

    res = bench(
        ["tightpack/PackMotion-v0", "tightpack/PackResidual-v0"],
        sizes=(1, 2),
        steps=3,
        threads=(1, 2),
        env_kwargs=FAST,
        event_steps=1,
    )
    rows = res["results"]
    assert {(r["env_id"], r["num_envs"], r["threads"]) for r in rows} == {
        (i, n, t) for i in ("tightpack/PackMotion-v0", "tightpack/PackResidual-v0") for n in (1, 2) for t in (1, 2)
    }
    for r in rows:
        assert r["steps"] == (1 if r["env_id"] in EVENT_IDS else 3)
        assert r["python_steps_per_s"] > 0 and r["rust_steps_per_s"] > 0 and r["python_overhead"] >= 0
