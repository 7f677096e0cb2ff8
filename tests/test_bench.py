"""``tightpack bench``: the one-run report of issue 5. Speeds are never
asserted here (the machines are shared and noisy); the report's structure,
the physical figures of the soap-bin scene and the target arithmetic are."""

from __future__ import annotations

import json
import math

import pytest

from tightpack import bench as B
from tightpack.cli import main
from tightpack.envs import ENV_IDS


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    js, md = out / "bench.json", out / "bench.md"
    assert main(["bench", "--quick", "--quiet", "--json", str(js), "--markdown", str(md)]) == 0
    return json.loads(js.read_text()), md.read_text()


def _stat_ok(d: dict, key: str) -> None:
    assert d[f"{key}_min"] <= d[key] <= d[f"{key}_max"], key
    assert d[key] > 0 and math.isfinite(d[key]), key


def test_soapbin_section_has_the_specification_keys_and_physics(quick_report):
    ours = quick_report[0]["soapbin"]
    for key in (
        "A.steps_per_s",
        "B.1thread_world_steps_per_s",
        "B.2thread_world_steps_per_s",
        "C.64x64.fast_fps",
        "C.320x240.fast_fps",
        "C.640x480.fast_fps",
        "C.640x480.noisy_fps",
        "D.steps_per_s",
    ):
        _stat_ok(ours, key)
        _stat_ok(ours["sleeping_on"], key)
    # The 3x3 grid rests on the floor with 5 mm gaps between neighbours: one
    # 4-point face contact per cuboid (the peers report 36 too).
    assert ours["S.contact_points"] == 36
    assert ours["S.max_grid_drift_m"] < 1e-4
    # The held cuboid sags by m g / k on the 400 N/m cup (0.1 kg).
    assert ours["S.held_sag_m"] == pytest.approx(0.1 * 9.81 / 400.0, rel=0.02)
    # The push moves the cuboid by the pusher's travel after contact: 4.9 cm
    # in the specification (the peers agree within 0.5 mm).
    assert ours["D.displacement_m"] == pytest.approx(0.049, abs=0.005)


def test_every_section_is_there(quick_report):
    report, md = quick_report
    assert report["quick"] is True and report["machine"]["cpu_count"] >= 1
    assert report["build_profile"] in ("debug", "release")
    ve = report["vector_env"]["results"]
    assert {r["env_id"] for r in ve} == set(ENV_IDS)
    for r in ve:
        assert r["python_steps_per_s_min"] <= r["python_steps_per_s"] <= r["python_steps_per_s_max"]
        assert r["rust_steps_per_s"] > 0 and r["python_overhead"] >= 0
    # the control-rate id at N = 16 with 1 and 2 threads (the overhead target's rows)
    assert {(r["num_envs"], r["threads"]) for r in ve if r["env_id"] == "tightpack/PackMotion-v0"} >= {(16, 1), (16, 2)}
    v1 = report["v1_bin"]
    assert v1["threads"] == 1 and v1["episodes"] == 1
    assert v1["wall_s_per_bin_min"] <= v1["wall_s_per_bin"] <= v1["wall_s_per_bin_max"]
    # seed 0 of the default scenario: V1 fills all 9 slots
    assert v1["slots_filled_rate"] == 1.0
    assert report["memory"] and all(m["bytes_per_env"] > 0 for m in report["memory"])
    assert [t["target"] for t in report["targets"]] == [t[0] for t in B.TARGETS]
    for t in report["targets"]:
        assert t["verdict"] in ("met", "not met", "n/a")
        if t["needs_peers"] or t["needs_full_run"]:
            assert t["verdict"] == "n/a"  # no peers in this run, and it is quick
        else:
            assert t["value"] is not None
    # whole episodes of every primitive-level id under its scripted action
    we = report["vector_env_episodes"]["results"]
    assert {r["env_id"] for r in we} == {i for i in ENV_IDS if i != "tightpack/PackMotion-v0"}
    for r in we:
        assert r["episodes"] >= 2 and r["steps"] >= r["episodes"] and r["python_steps_per_s"] > 0
        assert 1 <= r["mean_episode_length"]
    assert "## Targets (issue 5)" in md and "## Vector env" in md and "tightpack/PackResidual-v0" in md
    assert "## Primitive-level ids over whole episodes" in md


def test_targets_arithmetic_against_peer_figures():
    ours = {
        "A.steps_per_s": 30000.0,
        "D.steps_per_s": 10000.0,
        "B.1thread_world_steps_per_s": 100.0,
        "B.2thread_world_steps_per_s": 170.0,
        "C.64x64.fast_fps": 5000.0,
        "C.320x240.fast_fps": 1000.0,
    }
    mj = {"A.steps_per_s": 10000.0, "D.steps_per_s": 6000.0, "C.64x64.mj_multiray_fps": 100.0, "C.320x240.mj_multiray_fps": 200.0}
    pb = {"C.64x64.tinyrenderer_fps": 1000.0, "C.320x240.tinyrenderer_fps": 50.0}
    report = {
        "soapbin": ours,
        "peers": {"engines": {"mujoco": mj, "pybullet": pb, "other": {"error": "not installed"}}},
        "v1_bin": {"wall_s_per_bin": 1.5},
        "vector_env": {
            "results": [
                {"env_id": "tightpack/PackMotion-v0", "num_envs": 16, "python_overhead": 0.01},
                {"env_id": "tightpack/PackMotion-v0", "num_envs": 16, "python_overhead": 0.03},
                {"env_id": "tightpack/PackMotion-v0", "num_envs": 1, "python_overhead": 0.5},
            ]
        },
        "vector_env_episodes": {
            "results": [
                {"env_id": f"tightpack/{i}-v0", "num_envs": 16, "threads": t, "python_steps_per_s": v * t}
                for i, v in (("PackPlace", 60.0), ("PackPrimitive", 30.0), ("PackResidual", 80.0))
                for t in (1, 2)
            ]
        },
    }
    got = {t["target"]: (t["value"], t["verdict"]) for t in B._targets(report)}
    names = [t[0] for t in B.TARGETS]
    assert [t["needs_peers"] for t in B._targets(report)] == [True, True, False, True, True, False, False, False, False]
    # whole episodes: the slowest primitive-level id at N = 16, 2 and 1 threads
    assert got[names[7]] == (pytest.approx(60.0), "not met")
    assert got[names[8]] == (pytest.approx(30.0), "not met")
    report["vector_env_episodes"]["results"] = report["vector_env_episodes"]["results"][:4]
    assert B._targets(report)[7]["verdict"] == "n/a"  # an id missing
    assert got[names[0]] == (pytest.approx(3.0), "met")
    assert got[names[1]] == (pytest.approx(10000 / 6000), "not met")
    assert got[names[2]] == (pytest.approx(1.7), "not met")
    assert got[names[3]] == (pytest.approx(5.0), "not met")  # min(50, 5)
    assert got[names[4]] == (pytest.approx(5.0), "not met")  # min(5, 20)
    assert got[names[5]] == (1.5, "not met")
    assert got[names[6]] == (pytest.approx(0.03), "met")
