"""Recording and replay end to end through the command line and the gym envs.

* ``tightpack eval --record DIR`` then ``tightpack replay FILE --verify``
  passes (exit 0, ``VERIFIED``) on a pipeline recording, and fails (exit 1,
  naming the first diverging tick) on a copy with one tool target moved.
* ``record_dir`` on the gym envs (``gymnasium.make`` and ``make_vec``)
  writes one MCAP per episode, and ``McapEpisodes`` reads back exactly the
  observations, actions, rewards, reward terms and done flags the env
  returned.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("mcap_protobuf")

from mcap.stream_reader import StreamReader  # noqa: E402
from mcap.writer import CompressionType, Writer  # noqa: E402
from mcap import records as R  # noqa: E402

import tightpack  # noqa: E402,F401  (registers the ids)
from tightpack.cli import main  # noqa: E402
from tightpack.datasets import McapEpisodes, load_episode, read_recording  # noqa: E402


def _rewrite(src: Path, dst: Path, edit) -> None:
    """Copies a recording record by record (a well-formed file), passing each
    ``/replay/log`` payload (a dict) through ``edit(k, record)``."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start(profile="tightpack", library="test-rewrite")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        topic_of: dict[int, str] = {}
        k = 0
        for r in StreamReader(f, skip_magic=False, emit_chunks=False).records:
            if isinstance(r, R.Schema):
                schemas[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, R.Channel):
                channels[r.id] = w.register_channel(r.topic, r.message_encoding, schemas.get(r.schema_id, 0))
                topic_of[r.id] = r.topic
            elif isinstance(r, R.Metadata):
                w.add_metadata(r.name, dict(r.metadata))
            elif isinstance(r, R.Attachment):
                w.add_attachment(r.log_time, r.create_time, r.name, r.media_type, r.data)
            elif isinstance(r, R.Message):
                data = r.data
                if topic_of[r.channel_id] == "/replay/log":
                    rec = json.loads(data)
                    edit(k, rec)
                    k += 1
                    data = json.dumps(rec).encode()
                w.add_message(channels[r.channel_id], r.log_time, data, r.publish_time, r.sequence)
            elif isinstance(r, R.DataEnd):
                break
        w.finish()


@pytest.fixture(scope="module")
def v5_recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval_rec")
    rc = main(["eval", "--pipeline", "v5", "--episodes", "1", "--seed", "2", "--count", "2",
               "--threads", "1", "--record", str(out), "--quiet"])
    assert rc == 0
    files = sorted((out / "v5").glob("episode_*.mcap"))
    assert len(files) == 1
    return files[0]


def test_replay_verify_passes_on_a_pipeline_recording(v5_recording, capsys):
    capsys.readouterr()
    assert main(["replay", str(v5_recording), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "VERIFIED" in out, out
    n_hashes = int(re.search(r"(\d+) state hashes compared", out).group(1))
    assert n_hashes > 100, out
    # --summary with --verify prints both; the log channel is listed
    assert main(["replay", str(v5_recording), "--summary", "--verify"]) == 0
    out = capsys.readouterr().out
    assert "/replay/log" in out and "VERIFIED" in out
    assert "pipeline = v5" in out, out


def test_replay_verify_fails_on_a_tampered_recording(v5_recording, tmp_path, capsys):
    recs = [m.value for m in read_recording(v5_recording, topics=["/replay/log"]).messages]
    # the second tool target the tool actually moves to (the next record is later)
    moving = [i for i in range(len(recs) - 1)
              if recs[i]["op"] == "tool_target" and recs[i + 1]["tick"] > recs[i]["tick"]]
    k = moving[1]
    tick = recs[k]["tick"]

    def edit(j, rec):
        if j == k:
            rec["xyz_m"][1] += 0.004

    bad = tmp_path / "tampered.mcap"
    _rewrite(v5_recording, bad, edit)
    capsys.readouterr()
    assert main(["replay", str(bad), "--verify"]) == 1
    out = capsys.readouterr().out
    assert "FAILED" in out, out
    m = re.search(r"first divergence at tick (\d+)", out)
    assert m, out
    assert tick <= int(m.group(1)) <= tick + 24, (tick, out)
    assert "state hash" in out

    # an untouched copy through the same rewriter still verifies
    same = tmp_path / "copy.mcap"
    _rewrite(v5_recording, same, lambda j, rec: None)
    assert main(["replay", str(same), "--verify"]) == 0


def test_replay_verify_without_a_log_is_a_clear_error(tmp_path, capsys):
    # a rollout recording has no /replay/log: NotFoundError, exit status 2
    env = gym.make("tightpack/PackPlace-v0", scenario={"count": 2}, image_size=16, record_dir=str(tmp_path))
    env.reset(seed=0)
    env.close()
    f = next(tmp_path.glob("*.mcap"))
    assert main(["replay", str(f), "--verify"]) == 2
    assert "/replay/log" in capsys.readouterr().err


FAST = {"scenario": {"count": 2}, "image_size": 16, "max_episode_steps": 4}


def _same_obs(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype, k
        assert np.array_equal(a[k], b[k]), k


def test_single_env_rollouts_read_back_exactly(tmp_path):
    env = gym.make("tightpack/PackMotion-v0", record_dir=str(tmp_path), **FAST)
    rng = np.random.default_rng(0)
    want_obs, want_act, want_rew, want_done, want_terms = [], [], [], [], []
    finals = []
    for ep in range(2):
        obs, info = env.reset(seed=10 + ep)
        done = False
        while not done:
            a = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
            want_obs.append(obs)
            want_act.append(a)
            obs, r, term, trunc, info = env.step(a)
            done = term or trunc
            want_rew.append(r)
            want_done.append(done)
            want_terms.append({k[len("reward/"):]: v for k, v in info.items() if k.startswith("reward/")})
        finals.append(obs)
    env.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2, files
    eps = [load_episode(f) for f in files]
    assert [e.path for e in eps] == [str(f) for f in files]
    for e, fin in zip(eps, finals):
        _same_obs(e.final_observation, fin)
        assert read_recording(e.path).finished
    data = McapEpisodes(files, batch_size=3)
    obs, act, rew, done = data.arrays()
    assert act.shape == (len(want_act), 5)
    np.testing.assert_array_equal(act, np.stack(want_act).astype(np.float64))
    np.testing.assert_array_equal(rew, np.asarray(want_rew, dtype=np.float64))
    np.testing.assert_array_equal(done, np.asarray(want_done))
    _same_obs(obs, {k: np.stack([o[k] for o in want_obs]) for k in want_obs[0]})
    terms = {t: np.concatenate([e.reward_terms[t] for e in eps]) for t in eps[0].reward_terms}
    for t in want_terms[0]:
        np.testing.assert_array_equal(terms[t], [w[t] for w in want_terms])
    # a file cut mid-way (a killed run) reads back as a prefix of the episode
    cut = tmp_path / "cut" / files[0].name
    cut.parent.mkdir()
    raw = files[0].read_bytes()
    cut.write_bytes(raw[: int(len(raw) * 0.7)])
    part = load_episode(cut)
    n = part.action.shape[0]
    assert 1 <= n <= eps[0].action.shape[0]
    np.testing.assert_array_equal(part.action, eps[0].action[:n])
    _same_obs(part.observation, {k: v[:n] for k, v in eps[0].observation.items()})
    assert not read_recording(cut).finished
    # batches are the same rows
    batches = list(data)
    assert sum(b[1].shape[0] for b in batches) == len(want_act)
    np.testing.assert_array_equal(np.concatenate([b[1] for b in batches]), act)


def test_vector_env_rollouts_one_file_per_episode(tmp_path):
    venv = gym.make_vec("tightpack/PackMotion-v0", num_envs=2, record_dir=str(tmp_path), **FAST)
    rng = np.random.default_rng(1)
    obs, _ = venv.reset(seed=3)
    per_env: list[list] = [[], []]  # (obs, action, reward, done) per step per env
    steps = 9  # max 4 steps per episode: 2 finished episodes + 1 open per env
    for _ in range(steps):
        a = rng.uniform(-1, 1, size=venv.action_space.shape).astype(np.float32)
        nobs, r, term, trunc, info = venv.step(a)
        for i in range(2):
            per_env[i].append(({k: v[i].copy() for k, v in obs.items()}, a[i], r[i], bool(term[i] or trunc[i])))
        obs = nobs
    venv.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 6, [f.name for f in files]
    for i in range(2):
        mine = sorted(f for f in files if f"_env{i:03d}_" in f.name)
        assert len(mine) == 3
        # the open third episode was finished by close()
        assert all(read_recording(f).finished for f in mine)
        obs_r, act_r, rew_r, done_r = McapEpisodes(mine).arrays()
        rows = per_env[i]
        np.testing.assert_array_equal(act_r, np.stack([x[1] for x in rows]).astype(np.float64))
        np.testing.assert_array_equal(rew_r, np.asarray([x[2] for x in rows], dtype=np.float64))
        # the last step of the open episode is marked done by the reader's convention
        want_done = [x[3] for x in rows]
        want_done[-1] = True
        np.testing.assert_array_equal(done_r, want_done)
        _same_obs(obs_r, {k: np.stack([x[0][k] for x in rows]) for k in rows[0][0]})
        seeds = [int(read_recording(f).meta["seed"]) for f in mine]
        assert seeds[0] == 3 + i and len(set(seeds)) == 3


def test_recording_does_not_change_the_rollout(tmp_path):
    def run(**kw):
        env = gym.make("tightpack/PackMotion-v0", **FAST, **kw)
        obs, _ = env.reset(seed=5)
        out = [obs["proprio"].copy()]
        for t in range(6):
            a = np.full(5, 0.3 * np.sin(t), dtype=np.float32)
            obs, r, term, trunc, _ = env.step(a)
            out.append(np.append(obs["proprio"], r))
            if term or trunc:
                obs, _ = env.reset()
        env.close()
        return out

    a = run()
    b = run(record_dir=str(tmp_path))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
