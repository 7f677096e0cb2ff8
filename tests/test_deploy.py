"""``tightpack deploy`` against the emulated cell (FRI emulator on loopback
UDP driving the simulator, emulated SR300s): the report has the keys of
``tightpack eval`` plus ``deploy``; faults end the run with a typed reason;
bad input is a clear error naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tightpack import _core
from tightpack.cli import main
from tightpack.errors import ConfigError

CELL = str(Path(__file__).resolve().parents[1] / "config" / "cell.toml")


def test_deploy_emulated_reports_the_eval_keys_and_packs(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    rc = main(["deploy", "--cell", CELL, "--policy", "scripted-v2", "--count", "2", "--emulate", "--json", str(out), "--quiet"])
    assert rc == 0
    rep = json.loads(out.read_text())
    ev = json.loads(_core.evaluate_scripted("v2", "none", 1, 0, 1, None, "count = 2\n")[0])
    ev.pop("per_episode")
    assert set(rep) == set(ev) | {"deploy"}
    d = rep["deploy"]
    assert d["mode"] == "emulated" and d["ground_truth_metrics"] and d["fault"] is None
    # same seed, same pile: the emulated deploy packs like the simulation
    assert rep["slots_filled_rate"] >= ev["slots_filled_rate"] - 0.5
    assert abs(rep["volumetric_error_pct"] - ev["volumetric_error_pct"]) <= 50.0 + 1e-9


def test_injected_vacuum_loss_is_a_typed_failure(tmp_path: Path) -> None:
    # 0.5 s after the pick the part is still inside the init bin, where the
    # default rule (vacuum_lost = "by_phase") leaves a loss to the pipeline:
    # this is the stop rule's contract
    out = tmp_path / "out.json"
    hw = tmp_path / "hardware.toml"
    hw.write_text('vacuum_lost = "stop"\n')
    rc = main(
        ["deploy", "--cell", CELL, "--hardware", str(hw), "--policy", "scripted-v2", "--count", "1", "--seed", "1", "--emulate", "--inject", "vacuum_lost@100", "--record", str(tmp_path), "--json", str(out), "--quiet"]
    )
    assert rc == 3
    d = json.loads(out.read_text())["deploy"]
    assert d["failure_reason"] == "fault:vacuum_lost"
    assert d["fault"]["kind"] == "vacuum_lost"
    assert "[carrying" in d["fault"]["detail"]
    assert Path(d["recording"]).stat().st_size > 0
    summary = _core.recording_summary(d["recording"])
    assert "finished" in summary and "/hardware/fault" in summary


def test_dry_run_moves_nothing(tmp_path: Path) -> None:
    text = _core.deploy_policy("scripted-v1", scenario_toml="count = 1\n", emulate=True, dry_run=True)
    rep = json.loads(text)
    d = rep["deploy"]
    assert d["dry_run"] and d["motions"] > 0
    assert rep["transfer_success_rate"] == 0.0


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ConfigError, match="tightpack deploy --env"):
        _core.deploy_policy("policies/ppo.zip", emulate=True)
    with pytest.raises(ConfigError, match="policy"):
        _core.deploy_policy("scripted-v9", emulate=True)
    with pytest.raises(ConfigError, match=r"hardware.cartesian_speed_mps.*\(0, 0.275\]"):
        _core.deploy_policy("scripted-v1", hardware_toml="cartesian_speed_mps = 2.0\n", emulate=True)
    with pytest.raises(ConfigError, match="camera"):
        _core.deploy_policy("scripted-v1")
    with pytest.raises(ConfigError, match="only with emulate"):
        _core.deploy_policy("scripted-v1", faults_json='[{"fault": "disconnect", "trigger": {"at_cycle": 5}}]')
    assert main(["deploy", "--cell", CELL, "--policy", "scripted-v1", "--quiet"]) == 2  # no calibration, no --emulate
