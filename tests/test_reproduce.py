"""``tightpack reproduce`` (issue 14): the protocol, the constant-push
baseline and the per-placement trace in the Rust report, the report files,
and the same results bit for bit serially, on a process pool and on a Ray
cluster of a head and one worker node on 127.0.0.1."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tightpack import _core
from tightpack import reproduce as R
from tightpack.errors import ConfigError

FAST_CELL = _core.builtin_cell_toml("fast")


def test_protocol_has_every_figure_and_folds_the_papers_settings_into_one_job():
    p = R.protocol(quick=False)
    assert p.piles == 100 and p.ablation_piles == 20
    fig8 = p.figures["fig8"]
    assert {(m["version"], m["noise"]) for m, _ in fig8} == {(v, z) for v in R.VERSIONS for z in R.NOISES}
    assert all(len(jobs) == 100 for _, jobs in fig8)
    left = p.figures["fig9_left"]
    assert sorted({m["push_m"] for m, _ in left if m["method"] == "constant"}) == list(R.CONSTANT_PUSH_M)
    assert all(j.cell == "wide-goal" for _, jobs in left for j in jobs)
    # eps = 1.25 x and h = 0.25 x are the paper's settings: the same bins as Fig. 8's V2
    mid = {(m["noise"], m["expansion_x_noise"]): jobs for m, jobs in p.figures["fig9_middle"]}
    v2_high = next(jobs for m, jobs in fig8 if m == {"version": "v2", "noise": "high"})
    assert mid[("high", 1.25)] == v2_high[:20]
    right = {m["raise_x_height"]: jobs for m, jobs in p.figures["fig9_right"]}
    assert right[0.25] == mid[("low", 1.25)]
    # the corrections study's "ours" row is Fig. 8's V1
    corr = {(m["noise"], m["setting"]): jobs for m, jobs in p.figures["corrections"]}
    v1_low = next(jobs for m, jobs in fig8 if m == {"version": "v1", "noise": "low"})
    assert corr[("low", "ours")] == v1_low[:20]
    assert {j.execution_noise_x for j in corr[("high", "no execution noise")]} == {0.0}
    jobs = p.jobs()
    assert len(jobs) == len(set(jobs))
    # 1500 Fig. 8 bins + 2 x 8 x 20 Fig. 9 left + 2 x 3 x 20 middle + 4 x 20
    # right + 2 x 3 x 20 corrections
    assert len(jobs) == 1500 + 320 + 120 + 80 + 120
    with pytest.raises(ConfigError, match="piles"):
        R.protocol(piles=0)


def test_the_wide_goal_cell_only_grows_the_goal_bin():
    import tomllib

    base = tomllib.loads(_core.builtin_cell_toml("default"))
    wide = tomllib.loads(R.wide_goal_cell(_core.builtin_cell_toml("default")))
    assert wide["goal_bin"]["inner_size_m"] == pytest.approx([s + 0.10 for s in base["goal_bin"]["inner_size_m"]])
    wide["goal_bin"]["inner_size_m"] = base["goal_bin"]["inner_size_m"]
    assert wide == base
    # a partial cell file (defaults elsewhere) gets a [goal_bin] section
    partial = tomllib.loads(R.wide_goal_cell("[robot]\nreach_max_m = 0.7\n"))
    assert partial["goal_bin"]["inner_size_m"] == pytest.approx([0.40, 0.32])


def _one(version: str, noise: str, seed: int, ablation: dict | None = None) -> dict:
    text, _ = _core.evaluate_scripted(
        version, noise, 1, seed, 1, FAST_CELL, None, None, True, json.dumps(ablation) if ablation else None
    )
    return json.loads(text)


def test_the_placement_trace_matches_the_final_metrics_and_counts():
    rep = _one("v1", "low", 3)
    e = rep["per_episode"][0]
    trace = e["placements"]
    stats = e["log"]["stats"]
    # one entry per released object that ended its corrections, in order
    assert [p["transfers"] for p in trace] == list(range(1, len(trace) + 1))
    assert len(trace) >= 8 and trace[-1]["transfers"] <= stats["transfers"]
    assert all(a["corrections"] <= b["corrections"] for a, b in zip(trace, trace[1:]))
    assert trace[-1]["corrections"] <= stats["corrections"]
    # each entry names only the slots filled so far
    for k, p in enumerate(trace, start=1):
        assert sum(a is not None for a in p["adi_mm_per_slot"]) <= k
        assert p["adi_mm_per_slot"][p["slot"]] is not None
    # after the last placement, the filled slots' ADI is the final state's up
    # to the settling after the return home (well under a millimetre)
    final = e["metrics"]["adi_mm_per_slot"]
    for a, b in zip(trace[-1]["adi_mm_per_slot"], final):
        if a is not None:
            assert b == pytest.approx(a, abs=1.0)
    # the ground truth of the drags: one per pull that gripped (a pull whose
    # cup found no face grips nothing), short, never lifting the object
    drags = e["drags"]
    assert stats["corrections"] > 0 and 0 < len(drags) <= stats["corrections"]
    for d in drags:
        assert 0.0 <= d["tool_mm"] <= 50.0 and d["object_mm"] >= 0.0


def test_the_constant_push_baseline_and_the_ablation_fields_change_the_run():
    base = _one("v2", "low", 5)
    const = _one("v2", "low", 5, {"constant_push_m": 0.03})
    assert const["push_mm_per_placement"] == pytest.approx(30.0, abs=1e-6)
    assert base["push_mm_per_placement"] != pytest.approx(30.0, abs=1.0)
    wide_eps = _one("v2", "low", 5, {"expansion_x_noise": 0.0})
    assert wide_eps["per_episode"][0]["log"] != base["per_episode"][0]["log"] or wide_eps["adi_mm_mean"] != base["adi_mm_mean"]
    # the paper's settings spelled out are the plain run, bit for bit
    same = _one("v2", "low", 5, {"expansion_x_noise": 1.25, "raise_x_height": 0.25})
    for a, b in zip(same["per_episode"], base["per_episode"]):
        a.pop("wall_time_s"), b.pop("wall_time_s")
        assert a == b
    # so are the fine correction's defaults (V1: those rules off, the re-pick
    # and the turn past the cup's twist lag on)
    v1 = _one("v1", "low", 5)
    v1_same = _one(
        "v1",
        "low",
        5,
        {
            "min_progress_m": 0.0,
            "pull_overshoot_m": 0.0,
            "pull_yaw_overshoot_fraction": 1.0,
            "repick_rise_fraction": 0.4,
            "max_presses": 4,
        },
    )
    for a, b in zip(v1_same["per_episode"], v1["per_episode"]):
        a.pop("wall_time_s"), b.pop("wall_time_s")
        assert a == b
    # and each of the correction's settings changes the V1 run
    for abl in (
        {"execution_noise_x": 0.0},
        {"pull_overshoot_m": 0.0025},
        {"min_progress_m": 0.001},
        {"pull_yaw_overshoot_fraction": 0.0},
    ):
        other = _one("v1", "low", 5, abl)["per_episode"][0]
        assert (other["log"], other["drags"]) != (v1["per_episode"][0]["log"], v1["per_episode"][0]["drags"]), abl
    for bad, field in (
        ({"constant_push_m": -0.01}, "constant_push_m"),
        ({"raise_x_height": float("nan")}, "raise_x_height"),
        ({"execution_noise_x": 1.5}, "execution_noise_x"),
        ({"min_progress_m": -0.001}, "min_progress_m"),
        ({"pull_overshoot_m": 0.02}, "pull_overshoot_m"),
        ({"repick_rise_fraction": 2.5}, "repick_rise_fraction"),
        ({"pull_yaw_overshoot_fraction": 3.5}, "pull_yaw_overshoot_fraction"),
        ({"max_presses": 21}, "max_presses"),
    ):
        with pytest.raises(Exception, match=field):
            _one("v2", "low", 5, bad)
    with pytest.raises(Exception, match="expansion_x_noise, raise_x_height"):
        _one("v2", "low", 5, {"expansion": 1.0})


@pytest.fixture(scope="module")
def quick_serial(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("reproduce-serial")
    doc = R.reproduce(out, quick=True, workers=1, cell_toml=FAST_CELL, command="test serial")
    return out, doc


def test_quick_reproduction_writes_the_report_and_a_verdict_per_claim(quick_serial):
    out, doc = quick_serial
    for f in ("report.md", "reproduce.json", "fig8.png", "fig9.png", "fig10.png", "corrections.png"):
        assert (out / f).stat().st_size > 1000, f
    saved = json.loads((out / "reproduce.json").read_text())
    assert saved["jobs"] == len(saved["records"]) == len(R.protocol(quick=True).jobs())
    assert all(set(R.RECORD_FIELDS) == set(r) for r in saved["records"])
    figs = saved["figures"]
    assert set(figs) == {"fig8", "fig9_left", "fig9_middle", "fig9_right", "fig10", "corrections"}
    for name, fig in figs.items():
        assert fig["verdicts"], name
        allowed = ("holds", "does not hold") if name == "corrections" else ("reproduced", "differs")
        assert all(v["verdict"] in allowed for v in fig["verdicts"]), name
        # a claim that differs says why, from the records
        for v in fig["verdicts"]:
            assert (v["why"] != "") == (v["verdict"] in ("differs", "does not hold")), (name, v)
    # the corrections study: the drags' ground truth per setting
    rows = {r["setting"]: r for r in figs["corrections"]["rows"]["low"]}
    assert set(rows) == {n for n, _ in R.CORRECTION_SETTINGS}
    ours = next(r for r in saved["records"] if r["key"] == "v1 low seed=0 cell=default")
    assert rows["ours"]["drags"]["drags"] == len(ours["drags"])
    # the numbers are the records': Fig. 8's V1 at low noise over its one pile
    rec = next(r for r in saved["records"] if r["key"] == "v1 low seed=0 cell=default")
    row = figs["fig8"]["rows"]["low"]["v1"]
    assert row["transfer_rate"]["mean"] == rec["objects_transferred"] / rec["num_objects"]
    assert row["corrections_per_bin"]["mean"] == rec["corrections"]
    curve = row["recall_curve"]
    assert sorted(int(t) for t in curve) == list(range(1, 21))
    assert all(curve[str(a)]["mean"] <= curve[str(b)]["mean"] for a, b in zip(range(1, 20), range(2, 21)))
    md = (out / "report.md").read_text()
    assert "| fig9_middle |" in md and "Command: `test serial`" in md
    assert "why it differs" in md and "## Why V1 corrects more often" in md
    # the report can be rebuilt from the saved records alone
    again = R.reanalyse(out / "reproduce.json", out / "again")
    assert again["figures"] == saved["figures"]
    assert (out / "again" / "report.md").read_text() == md


def test_reuse_keeps_the_saved_records_and_runs_only_the_rest(quick_serial, tmp_path):
    out, doc = quick_serial
    saved = json.loads((out / "reproduce.json").read_text())
    # every record reusable: nothing runs, the same results
    again = R.reproduce(tmp_path / "all", quick=True, cell_toml=FAST_CELL, reuse=out / "reproduce.json", plots=False)
    assert again["reused"]["records"] == again["jobs"] and again["cpu_s"] == 0.0
    assert R.results_digest(again["records"]) == R.results_digest(doc["records"])
    # a record without a field this version writes (an older run) runs again
    old = dict(saved)
    old["records"] = [dict(r) for r in saved["records"]]
    # (a V1 bin that corrected; one without corrections is reused with no drags)
    stale = next(r for r in old["records"] if r["corrections"] > 0)
    del stale["drags"]
    calm = next(r for r in old["records"] if r["corrections"] == 0)
    del calm["drags"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    part = R.reproduce(tmp_path / "part", quick=True, cell_toml=FAST_CELL, reuse=tmp_path / "old.json", plots=False)
    assert part["reused"]["records"] == part["jobs"] - 1
    assert R.results_digest(part["records"]) == R.results_digest(doc["records"])
    assert "Records reused from" in (tmp_path / "part" / "report.md").read_text()
    with pytest.raises(ConfigError, match="not a reproduce.json"):
        R.reusable_records(tmp_path / "part" / "report.md")


def test_rerun_if_failure_reruns_exactly_the_records_that_count_it(quick_serial, tmp_path):
    out, doc = quick_serial
    saved = json.loads((out / "reproduce.json").read_text())
    # mark two records as having had a failure no quick bin counts: exactly
    # those run again, and give what they gave (same code), the rest is kept
    doc2 = dict(saved)
    doc2["records"] = [dict(r, failures=dict(r["failures"])) for r in saved["records"]]
    for r in doc2["records"][:2]:
        r["failures"]["made_up_failure"] = 1
    (tmp_path / "marked.json").write_text(json.dumps(doc2))
    keep = R.reusable_records(tmp_path / "marked.json", ["made_up_failure"])
    assert set(keep) == {r["key"] for r in saved["records"][2:]}
    assert len(R.reusable_records(tmp_path / "marked.json")) == len(saved["records"])
    part = R.reproduce(tmp_path / "p", quick=True, cell_toml=FAST_CELL, reuse=tmp_path / "marked.json",
                       rerun_failures=["made_up_failure"], plots=False)
    assert part["reused"]["records"] == part["jobs"] - 2
    assert part["reused"]["rerun_failures"] == ["made_up_failure"]
    assert R.results_digest(part["records"]) == R.results_digest(doc["records"])
    assert "every saved bin that counted `made_up_failure`" in (tmp_path / "p" / "report.md").read_text()
    with pytest.raises(ConfigError, match="needs --reuse"):
        R.reproduce(None, quick=True, cell_toml=FAST_CELL, rerun_failures=["double_lift"])
    # NAME>=K: only the records that count it at least K times
    doc2["records"][0]["failures"]["made_up_failure"] = 3
    (tmp_path / "marked.json").write_text(json.dumps(doc2))
    keep = R.reusable_records(tmp_path / "marked.json", ["made_up_failure>=2"])
    assert set(keep) == {r["key"] for r in saved["records"][1:]}
    assert R.parse_rerun_failure("push_toppled>=2") == ("push_toppled", 2)
    assert R.parse_rerun_failure("push_failed:push_max_iters") == ("push_failed:push_max_iters", 1)
    for bad in ("a b", "", "x>=0", "x>=", ">=2", "x>=two"):
        with pytest.raises(ConfigError, match="not a failure name"):
            R.reproduce(None, quick=True, cell_toml=FAST_CELL, reuse=tmp_path / "marked.json", rerun_failures=[bad])


def test_rerun_if_job_reruns_exactly_the_records_of_matching_jobs(quick_serial, tmp_path):
    out, doc = quick_serial
    saved = out / "reproduce.json"
    recs = json.loads(saved.read_text())["records"]
    # one version, all its bins; a conjunction narrows it; entries are OR'ed
    v2 = {r["key"] for r in recs if r["job"]["version"] == "v2"}
    v2_adaptive = {r["key"] for r in recs if r["job"]["version"] == "v2" and r["job"]["constant_push_m"] is None}
    v4 = {r["key"] for r in recs if r["job"]["version"] == "v4"}
    assert v2_adaptive and v2_adaptive < v2 and v4
    everything = {r["key"] for r in recs}
    assert set(R.reusable_records(saved, rerun_jobs=["version=v2"])) == everything - v2
    assert set(R.reusable_records(saved, rerun_jobs=["version=V2,constant_push_m=none"])) == everything - v2_adaptive
    assert set(R.reusable_records(saved, rerun_jobs=["version=v2,constant_push_m=none", "version=v4"])) == (
        everything - v2_adaptive - v4
    )
    # with the same code the rerun bins give what they gave
    part = R.reproduce(tmp_path / "p", quick=True, cell_toml=FAST_CELL, reuse=saved, rerun_jobs=["version=v4"],
                       plots=False)
    assert part["reused"]["records"] == part["jobs"] - len(v4)
    assert part["reused"]["rerun_jobs"] == ["version=v4"]
    assert R.results_digest(part["records"]) == R.results_digest(doc["records"])
    assert "every saved bin whose job matched `version=v4`" in (tmp_path / "p" / "report.md").read_text()
    with pytest.raises(ConfigError, match="needs --reuse"):
        R.reproduce(None, quick=True, cell_toml=FAST_CELL, rerun_jobs=["version=v1"])
    for bad in ("version", "pipeline=v1", "version=", "version=v1,,noise=low"):
        with pytest.raises(ConfigError, match="not FIELD=VALUE"):
            R.reproduce(None, quick=True, cell_toml=FAST_CELL, reuse=saved, rerun_jobs=[bad])


def test_a_process_pool_gives_the_serial_results_bit_for_bit(quick_serial):
    _, doc = quick_serial
    p = R.protocol(quick=True)
    jobs = p.jobs()[:6]
    pooled = R.execute(jobs, R._cells(FAST_CELL), workers=2)
    assert R.results_digest(pooled) == R.results_digest(doc["records"][:6])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_ray_cluster_of_a_head_and_a_worker_gives_the_serial_results(quick_serial, tmp_path):
    pytest.importorskip("ray")
    ray_bin = Path(sys.executable).with_name("ray")
    assert ray_bin.exists(), "the ray extra installs the `ray` CLI beside python"
    _, doc = quick_serial
    port = _free_port()
    # Ray's AF_UNIX socket paths must stay under 108 bytes: a short folder
    import tempfile

    env_tmp = Path(tempfile.mkdtemp(prefix="tpray-", dir="/tmp" if Path("/tmp").is_dir() else None))
    # Ray 2.61 requires token authentication for clusters started with
    # `ray start`: one random token for the head, the worker and the client.
    # (It also reports and binds the host's primary interface whatever
    # --node-ip-address says; the token keeps the short-lived cluster closed.)
    import os
    import secrets

    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    common = ["--disable-usage-stats", "--num-cpus=1", "--include-dashboard=false"]
    head = [str(ray_bin), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", *common,
            f"--temp-dir={env_tmp}"]
    worker = [str(ray_bin), "start", f"--address=127.0.0.1:{port}", "--node-ip-address=127.0.0.1", *common[:2]]
    try:
        subprocess.run(head, check=True, capture_output=True, timeout=180, env=env)
        subprocess.run(worker, check=True, capture_output=True, timeout=180, env=env)
        out = tmp_path / "ray-out"
        cell = tmp_path / "cell-fast.toml"
        cell.write_text(FAST_CELL)
        r = subprocess.run(
            [sys.executable, "-m", "tightpack.cli", "reproduce", "--quick", "--quiet", "--out", str(out),
             "--ray", f"127.0.0.1:{port}", "--cell", str(cell)],
            capture_output=True, text=True, timeout=900, env=env,
        )
        assert r.returncode == 0, r.stderr[-3000:]
        got = json.loads((out / "reproduce.json").read_text())
        assert got["ran_on"] == f"Ray (127.0.0.1:{port})"
        assert R.results_digest(got["records"]) == R.results_digest(doc["records"])
        assert got["figures"] == doc["figures"]
    finally:
        subprocess.run([str(ray_bin), "stop", "--force"], capture_output=True, timeout=120, env=env)
        shutil.rmtree(env_tmp, ignore_errors=True)


def test_reproduce_cli_errors_are_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "tightpack.cli", "reproduce", "--quick", "--piles", "0", "--out", str(tmp_path)],
        capture_output=True, text=True,
    )
    assert r.returncode == 2 and "--piles" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "tightpack.cli", "reproduce", "--quick", "--cell", str(tmp_path / "nope.toml")],
        capture_output=True, text=True,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no such file" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "tightpack.cli", "reproduce", "--quick", "--quiet", "--out", str(tmp_path / "o"),
         "--reuse", str(tmp_path / "nope.json")],
        capture_output=True, text=True,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not a reproduce.json" in r.stderr
