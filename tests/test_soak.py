"""``tightpack soak`` (issue 17): the CI scale of the soak and the SIGKILL
crash test must pass, and each of its checks must be able to fail: a
diverging rerun, a corrupted or foreign recording, a reward outside the
declared range, a non-finite observation."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tightpack import soak as S
from tightpack.cli import main
from tightpack.envs import ENV_IDS, TightpackEnv, TightpackVectorEnv

pytest.importorskip("mcap")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("soak")
    js = out / "report.json"
    rc = main(["soak", "--quick", "--quiet", "--out", str(out), "--json", str(js)])
    return rc, json.loads(js.read_text()), out


def test_quick_soak_passes_every_contract(quick):
    rc, rep, out = quick
    assert rc == 0, S.markdown(rep)
    assert rep["ok"]
    assert [s["env_id"] for s in rep["soak"]] == [S.MOTION_ID, *S.EVENT_IDS]
    for s in rep["soak"]:
        c = s["checks"]
        assert c["nonfinite_obs_values"] == c["nonfinite_rewards"] == c["nonfinite_info_values"] == 0
        assert c["obs_values_outside_space"] == 0 and c["rewards_outside_range"] == 0
        lo, hi = c["reward_range"]
        assert lo <= c["reward_min"] <= c["reward_max"] <= hi
        assert s["episodes"] > 0 and s["spot_checks"], "episodes ended and were rerun"
        assert all(x["match"] for x in s["spot_checks"])
        assert len(s["rss"]["samples"]) >= 3
    # the motion id runs long enough at this scale for its RSS to be judged
    motion = rep["soak"][0]
    assert motion["rss"]["growth_judged"] and motion["rss"]["growth"] < S.MAX_RSS_GROWTH
    for name in ("eval", "rollout"):
        c = rep["crash"][name]
        assert c["ok"] and c["bad"] == 0 and c["kills"] == 3
        assert c["reference_files"] >= 2 and all(c["reference_verified"].values())
        assert c["files_checked"] > 0
        assert c["finished_identical"] + c["interrupted_prefix"] == c["files_checked"]
    assert rep["crash"]["eval"]["reference_check"] == "re-simulation"
    assert {p.name for p in out.iterdir()} >= {"soak.json", "soak.md", "soak-rss.png"}
    assert "| PackMotion-v0 |" in (out / "soak.md").read_text()


def test_reward_range_is_declared_and_holds_the_terms():
    # default task: 9 objects; the Rust `reward_range` (golden in its unit test)
    lo, hi = TightpackEnv("tightpack/PackPlace-v0").reward_range
    assert lo == pytest.approx(-10 - 10 - 5 - 45 - 0.01 - 0.5) and hi == 20.0
    lo, hi = TightpackVectorEnv("tightpack/PackMotion-v0", num_envs=2).reward_range
    assert lo == pytest.approx(-10 - 10 - 5 - 45 - 0.001 - 4.0) and hi == pytest.approx(24.0)
    for env_id in ENV_IDS:
        lo, hi = TightpackEnv(env_id, scenario={"count": 2}).reward_range
        assert lo < 0 < hi and np.isfinite([lo, hi]).all(), env_id
        # fewer objects, a tighter lower bound (each object leaving the bins costs 5)
        assert lo > TightpackEnv(env_id).reward_range[0]


def _logged_episode(env_id: str, kw: dict, seed: int, steps: int) -> dict:
    env = TightpackEnv(env_id, **kw)
    o, _ = env.reset(seed=seed)
    rng = np.random.default_rng(1)
    ep = {"k": 0, "first": S._obs_hash(o, -1), "actions": [], "hashes": []}
    for _ in range(steps):
        a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        o, r, te, tr, _ = env.step(a)
        ep["actions"].append(a.tolist())
        ep["hashes"].append(S._step_hash(o, -1, float(r), bool(te), bool(tr)))
        if te or tr:
            break
    return ep


def test_spot_check_matches_a_rerun_and_catches_a_divergence():
    kw = {"max_episode_steps": 12}
    ep = _logged_episode(S.MOTION_ID, kw, 7, 12)
    assert S.spot_check(S.MOTION_ID, kw, 7, ep) == {"match": True, "first_diff_step": None}
    # another seed: the first observation differs
    assert S.spot_check(S.MOTION_ID, kw, 8, ep) == {"match": False, "first_diff_step": 0}
    # the second episode of the stream is another pile
    assert S.spot_check(S.MOTION_ID, kw, 7, dict(ep, k=1))["first_diff_step"] == 0
    # a changed action diverges at that step
    bad = dict(ep, actions=[list(a) for a in ep["actions"]])
    bad["actions"][5] = [-x for x in bad["actions"][5]]
    assert S.spot_check(S.MOTION_ID, kw, 7, bad) == {"match": False, "first_diff_step": 6}


def test_check_run_files_flags_corrupt_foreign_and_non_prefix_files(tmp_path):
    ref = tmp_path / "ref"
    assert main(["eval", "--policy", "v1", "--episodes", "1", "--count", "2", "--threads", "1", "--quiet",
                 "--record", str(ref)]) == 0  # fmt: skip
    files = sorted(p.relative_to(ref) for p in ref.rglob("*.mcap"))
    assert len(files) == 1
    keys = {p: S._message_keys(ref / p)[0] for p in files}
    run = tmp_path / "run"
    shutil.copytree(ref, run)
    assert S.check_run_files(ref, keys, run)["finished_identical"] == 1
    f = run / files[0]
    data = (ref / files[0]).read_bytes()
    # a crash: the file cut in the middle reads as an exact prefix
    f.write_bytes(data[: len(data) // 2])
    got = S.check_run_files(ref, keys, run)
    assert got["interrupted_prefix"] == 1 and got["bad"] == 0
    # a flipped byte in the summary section of a finished file: finished but not identical
    flip = bytearray(data)
    flip[-40] ^= 0xFF
    f.write_bytes(bytes(flip))
    got = S.check_run_files(ref, keys, run)
    assert got["bad"] == 1 and got["problems"], got
    # a file the reference run never wrote
    f.write_bytes(data)
    (f.parent / "episode_999999.mcap").write_bytes(data)
    got = S.check_run_files(ref, keys, run)
    assert got["bad"] == 1 and "no such file" in got["problems"][0]


def test_checks_count_values_outside_the_contract():
    venv = TightpackVectorEnv(S.MOTION_ID, num_envs=2)
    c = S._Checks(venv)
    obs, _ = venv.reset(seed=0)
    c.obs(obs)
    assert c.out_of_space == 0 and c.nonfinite_obs == 0
    bad = {k: v.copy() for k, v in obs.items()}
    bad["proprio"][0, 0] = np.nan
    bad["proprio"][1, 1] = 1e6
    c.obs(bad)
    assert c.nonfinite_obs == 1 and c.out_of_space == 1  # NaN compares false with both bounds
    lo, hi = venv.reward_range
    c.step(np.array([lo - 1.0, np.inf]), {"reward/x": np.array([0.0, np.nan])})
    assert c.reward_out_of_range == 2 and c.nonfinite_reward == 1 and c.nonfinite_info == 1


def test_finished_ids_are_kept_and_a_resume_runs_only_the_rest(quick, tmp_path):
    """Each id's row is written to ``soak.partial.json`` as it finishes; a
    ``--resume`` with the same settings keeps the finished rows and runs only
    what is missing (here: the last id, whose row is taken out as if the run
    had died there); other settings start afresh."""
    _, rep, out = quick
    part = json.loads((out / "soak.partial.json").read_text())
    assert [s["env_id"] for s in part["soak"]] == [s["env_id"] for s in rep["soak"]]
    assert part["settings"] == rep["settings"] and "crash" in part
    died = dict(part, soak=part["soak"][:-1])
    del died["crash"]
    (tmp_path / "soak.partial.json").write_text(json.dumps(died))
    rc = main(["soak", "--quick", "--quiet", "--part", "soak", "--out", str(tmp_path), "--resume"])
    assert rc == 0
    again = json.loads((tmp_path / "soak.json").read_text())
    assert again["resumed"] == [s["env_id"] for s in part["soak"][:-1]]
    assert [s["env_id"] for s in again["soak"]] == [s["env_id"] for s in rep["soak"]]
    assert again["soak"][:-1] == part["soak"][:-1], "finished rows are kept as they were"
    last = again["soak"][-1]
    assert last["env_id"] == rep["soak"][-1]["env_id"] and last["ok"]
    # another seed: the checkpoint is not used
    assert S._resumable(tmp_path / "soak.partial.json", dict(rep["settings"], seed=1)) == {}
    assert main(["soak", "--quick", "--quiet", "--resume"]) == 2  # --resume needs --out
