"""Issue 15, configs: seeds outside [0, 2**63) are rejected everywhere with a
ConfigError naming the argument and the range, and every CLI error is one
line on stderr with exit status 2 (choice names case-insensitive or listed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tightpack
from tightpack import _core, cli
from tightpack.errors import ConfigError
from tightpack.evaluation import run_env_episodes, run_pipeline_episodes
from tightpack.seeding import SEED_BOUND, check_seed

from conftest import FAST

ENV = "tightpack/PackMotion-v0"
RANGE = "[0, 2**63)"


# --- seeds ---------------------------------------------------------------


def test_check_seed_contract():
    assert SEED_BOUND == 2**63
    assert check_seed(0) == 0
    assert check_seed(np.int64(7)) == 7 and type(check_seed(np.int64(7))) is int
    assert check_seed(2**63 - 1) == 2**63 - 1
    for bad in (-1, 2**63, 2**70):
        with pytest.raises(ConfigError, match=r"seed = -?\d+ is out of range: allowed integers in \[0, 2\*\*63\)"):
            check_seed(bad)
    with pytest.raises(ConfigError, match=r"allowed \[0, 2\*\*63 - 3\]"):
        check_seed(2**63 - 2, count=3)
    assert check_seed(2**63 - 3, count=3) == 2**63 - 3
    for bad in (1.5, "3", True, None):
        with pytest.raises(ConfigError, match="must be an integer"):
            check_seed(bad)


@pytest.mark.parametrize("seed", [2**70, 2**63, -1])
def test_single_env_reset_rejects_out_of_range_seeds(seed):
    env = gym.make(ENV, **FAST)
    try:
        with pytest.raises(ConfigError) as e:
            env.reset(seed=seed)
        assert "reset(seed=...)" in str(e.value) and RANGE in str(e.value), str(e.value)
        assert str(seed) in str(e.value)
        # the env still works after the refused reset
        obs, _ = env.reset(seed=2**63 - 1)
        assert set(obs) == set(env.observation_space.spaces)
    finally:
        env.close()


def test_vector_env_reset_rejects_seeds_whose_range_leaves_2_63():
    venv = gym.make_vec(ENV, num_envs=2, **FAST)
    try:
        # env i gets seed + i: 2**63 - 1 would need 2**63 for env 1
        with pytest.raises(ConfigError, match=r"reset\(seed=\.\.\.\) = 9223372036854775807 .*allowed \[0, 2\*\*63 - 2\]"):
            venv.reset(seed=2**63 - 1)
        with pytest.raises(ConfigError, match=r"reset\(seed=\[\.\.\.\]\)\[1\] = -5 is out of range"):
            venv.reset(seed=[3, -5])
        with pytest.raises(ConfigError, match="out of range"):
            venv.reset(seed=-1)
        venv.reset(seed=2**63 - 2)
    finally:
        venv.close()


def test_core_entry_points_reject_out_of_range_seeds():
    b = _core.Batch(ENV, 1, 1, json.dumps(FAST), None)
    for bad in (2**63, 2**64, 2**70, -1):
        with pytest.raises(ConfigError, match=r"seed -?\d+ is out of range: allowed integers in \[0, 2\*\*63\)"):
            b.reset([bad])
    for bad in (-1, 2**63, 2**80):
        with pytest.raises(ConfigError, match=r"out of range: allowed integers in \[0, 2\*\*63\)"):
            _core.evaluate_scripted("v1", "low", 1, bad)
        with pytest.raises(ConfigError, match="out of range"):
            _core.deploy_policy("scripted-v1", seed=bad, emulate=True, dry_run=True)
        with pytest.raises(ConfigError, match="out of range"):
            _core.bench_raw(ENV, 1, 1, 1, "{}", bad)
    # seed + k for the episodes / envs must stay below 2**63 too
    with pytest.raises(ConfigError, match=r"`seed`: got 9223372036854775806, allowed \[0, 2\*\*63 - 3\]"):
        _core.evaluate_scripted("v1", "low", 3, 2**63 - 2)
    with pytest.raises(ConfigError, match=r"allowed \[0, 2\*\*63 - 2\]"):
        _core.bench_raw(ENV, 2, 1, 1, json.dumps(FAST), 2**63 - 1)
    # not an int: pyo3's TypeError naming the argument
    with pytest.raises(TypeError, match="seed"):
        _core.evaluate_scripted("v1", "low", 1, 1.5)


def test_evaluation_rejects_seed_ranges_before_running():
    with pytest.raises(ConfigError, match=r"seed = 9223372036854775807 is out of range: allowed \[0, 2\*\*63 - 2\]"):
        run_pipeline_episodes("v1", noise="low", episodes=2, seed=2**63 - 1)
    with pytest.raises(ConfigError, match=r"allowed \[0, 2\*\*63 - 4\]"):
        run_env_episodes(ENV, "zero", episodes=4, seed=2**63 - 2)


def test_batch_rejects_negative_thread_counts():
    from tightpack.envs import TightpackVectorEnv

    with pytest.raises(ConfigError, match=r"num_threads must be an integer >= 0"):
        TightpackVectorEnv(ENV, num_envs=1, num_threads=-1, **FAST)


# --- the CLI ---------------------------------------------------------------


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    """``tightpack ARGV`` in-process: the exit status and stderr."""
    try:
        rc = cli.main(list(argv))
    except SystemExit as e:  # argparse errors
        rc = e.code
    err = capsys.readouterr().err
    return rc, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"not one line: {err!r}"
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "bin.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    (tmp_path / "nul.toml").write_bytes(b"count = 3\n\x00\x00")
    (tmp_path / "typo.toml").write_text("[init_bin]\nfrction = 0.6\n")
    (tmp_path / "overlap.toml").write_text("[init_bin.pose]\nxyz_m = [0.5, -0.1, 0.0]\n")
    (tmp_path / "face.toml").write_text('face = "sideways"\n')
    (tmp_path / "big.toml").write_text("count = 28\n")
    cell = Path(__file__).resolve().parent.parent / "config" / "cell-deploy.toml"
    return {p.stem: str(p) for p in tmp_path.iterdir()} | {
        "missing": str(tmp_path / "missing.toml"),
        "dir": str(tmp_path),
        "cell": str(cell),
    }


@pytest.mark.parametrize(
    "argv, expect",
    [
        (["eval", "--cell", "{missing}"], "TightpackIOError: --cell {missing}: no such file"),
        (["eval", "--scenario", "{missing}"], "TightpackIOError: --scenario {missing}: no such file"),
        (["eval", "--cell", "{dir}"], "--cell {dir}: is a directory"),
        (["eval", "--cell", "{bin}"], "ConfigError: --cell {bin}: not a UTF-8 text file"),
        (["eval", "--scenario", "{nul}"], "ConfigError: --scenario {nul}: a binary file"),
        (["deploy", "--cell", "{missing}", "--policy", "scripted-v1", "--emulate"], "--cell {missing}: no such file"),
        (["deploy", "--cell", "{bin}", "--policy", "scripted-v1", "--emulate"], "--cell {bin}: not a UTF-8 text file"),
        # the realtime rehearsal's settings: emulation only, in range
        (["deploy", "--cell", "{cell}", "--policy", "scripted-v1", "--realtime"], "--realtime, --jitter-ms and --packet-loss need --emulate"),
        (
            ["deploy", "--cell", "{cell}", "--policy", "scripted-v1", "--emulate", "--realtime", "--jitter-ms", "7"],
            "invalid config field `hardware.emulator.jitter_ms`: got 7, allowed [0, 5)",
        ),
        (
            ["deploy", "--cell", "{cell}", "--policy", "scripted-v1", "--emulate", "--packet-loss", "0.9"],
            "invalid config field `hardware.emulator.packet_loss`: got 0.9",
        ),
        # config errors from the core: one line naming the field
        (["eval", "--cell", "{typo}"], "line 2, column 1 (`frction = 0.6`): unknown field `frction`"),
        (["eval", "--cell", "{overlap}"], "invalid config field `init_bin.pose.xyz_m, goal_bin.pose.xyz_m`"),
        (["eval", "--scenario", "{face}"], 'unknown face "sideways": allowed wide, narrow or end (any case)'),
        (["eval", "--scenario", "{big}", "--episodes", "1"], "invalid config field `scenario.count`: got 28, allowed [1, 27]"),
        # seeds: argparse range, then the episodes' seed + k
        (["eval", "--seed", "-1"], "tightpack eval: error: argument --seed: -1 is out of range: allowed [0, 2**63)"),
        (["eval", "--seed", str(2**63)], f"argument --seed: {2**63} is out of range: allowed [0, 2**63)"),
        (["eval", "--seed", "x"], "argument --seed: 'x' is not an integer"),
        (["eval", "--seed", str(2**63 - 1), "--episodes", "2"], "ConfigError: seed = 9223372036854775807 is out of range"),
        (["deploy", "--cell", "c", "--policy", "scripted-v1", "--seed", str(2**70)], "argument --seed"),
        (["evaluate", "--env", ENV, "--seed", "-3"], "argument --seed: -3 is out of range"),
        (["train", "--env", ENV, "--seed", str(2**32)], "argument --seed: 4294967296 is out of range: allowed [0, 2**32)"),
        # thread and count ranges
        (["eval", "--threads", "-1"], "argument --threads: -1 is out of range: allowed [0, 1024] (0 = all cores)"),
        (["eval", "--threads", "100000"], "argument --threads: 100000 is out of range"),
        (["bench", "--vector-env-only", "--threads", "1", "-2"], "argument --threads: -2 is out of range"),
        (["eval", "--episodes", "0"], "argument --episodes: 0 is out of range: allowed >= 1"),
        (["eval", "--count", "0"], "argument --count: 0 is out of range"),
        (["evaluate", "--env", ENV, "--num-envs", "0"], "argument --num-envs: 0 is out of range"),
        # choice names: listed when wrong
        (["eval", "--noise", "loud"], "argument --noise: 'loud' is not one of none, low, high (any case)"),
        (["eval", "--pipeline", "v9"], "argument --pipeline: 'v9' is not one of v1, v2, v3, v4, v5, all"),
        (["train", "--env", ENV, "--algo", "dqn"], "argument --algo: 'dqn' is not one of ppo, sac"),
        (["deploy", "--cell", "c", "--policy", "p", "--inject", "meteor@3"], "fault `meteor`, allowed safety_stop"),
        (["nonsense"], "tightpack: error: argument command: invalid choice"),
        (["compare", "--seed", "-1"], "argument --seed: -1 is out of range: allowed [0, 2**32)"),
        (["compare", "--noise", "low", "loud"], "argument --noise: 'loud' is not one of none, low, high"),
        (["compare", "--budget-min", "0"], "argument --budget-min: 0 is out of range: allowed a finite number > 0"),
        (["compare", "--workers", "0"], "argument --workers: 0 is out of range"),
    ],
)
def test_cli_errors_are_one_line_with_status_2(capsys, files, argv, expect):
    argv = [a.format(**files) for a in argv]
    if argv[0] in ("eval", "deploy", "bench"):
        argv.append("--quiet")  # no progress line before the error
    rc, err = run_cli(capsys, *argv)
    line = one_line(err)
    assert rc == 2, (rc, err)
    assert expect.format(**files) in line, line


def test_cli_choice_names_are_case_insensitive():
    p = cli.build_parser()
    a = p.parse_args(["eval", "--noise", "HIGH", "--pipeline", "V2"])
    assert (a.noise, a.pipeline) == ("high", "v2")
    a = p.parse_args(["train", "--env", ENV, "--algo", "SAC"])
    assert a.algo == "sac"
    a = p.parse_args(["compare", "--algo", "PPO", "--noise", "Low", "HIGH", "--train-noise", "None"])
    assert (a.algo, a.noise, a.train_noise) == (["ppo"], ["low", "high"], "none")
    a = p.parse_args(["deploy", "--cell", "c", "--policy", "p", "--noise", "Low", "--inject", "Vacuum_Lost@5"])
    assert a.noise == "low" and a.inject == [{"fault": "vacuum_lost", "trigger": {"held_for": 5}}]
    assert cli._policy_name("V1") == "v1"
    assert cli._policy_name("Scripted-V1") == "scripted-v1"
    assert cli._policy_name("Random") == "random"
    assert cli._policy_name("runs/Model.zip") == "runs/Model.zip"


def test_cli_error_subprocess_exit_status_and_stderr(tmp_path):
    """The console entry point itself: status 2 and one stderr line."""
    code = "import sys; from tightpack.cli import main; sys.exit(main(sys.argv[1:]))"
    missing = str(tmp_path / "nope.toml")
    for argv, expect in [
        (["eval", "--cell", missing], f"tightpack: error: TightpackIOError: --cell {missing}: no such file"),
        (["eval", "--seed", "-1"], "tightpack eval: error: argument --seed: -1 is out of range"),
    ]:
        r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r
        assert r.stdout == ""
        assert one_line(r.stderr).startswith(expect), r.stderr


def test_gym_scenario_face_names_are_case_insensitive():
    for face in ("narrow", "Narrow", "NARROW"):
        env = gym.make(ENV, scenario={"count": 2, "face": face}, image_size=40)
        env.close()
    with pytest.raises(ConfigError, match=r"unknown face \"Side\": allowed wide, narrow or end"):
        gym.make(ENV, scenario={"count": 2, "face": "Side"}, image_size=40)


def test_readme_lists_the_face_names():
    text = (Path(tightpack.__file__).resolve().parents[2] / "README.md").read_text()
    assert "`wide`, `narrow` or `end`" in text


def test_cli_count_overrides_the_scenario_count_at_the_top_level():
    assert cli._with_count(None, 3) == "count = 3\n"
    assert cli._with_count("count = 9\nface = 'narrow'\n", 2) == "count = 2\nface = 'narrow'\n"
    # a count inside a table is the table's, and the new one stays top-level
    mixed = "[[mixed]]\nobject = 'soap'\ncount = 4\n"
    assert cli._with_count(mixed, 2) == "count = 2\n" + mixed


def test_cli_count_and_scenario_count_run(tmp_path, capsys):
    sc = tmp_path / "sc.toml"
    sc.write_text("count = 3\n")
    out = tmp_path / "out.json"
    rc = cli.main(["eval", "--scenario", str(sc), "--count", "1", "--episodes", "1", "--noise", "NONE",
                   "--quiet", "--json", str(out)])
    # (a duplicate key, exit status 2, before --count replaced the file's count)
    assert rc == 0, capsys.readouterr().err
    rep = json.loads(out.read_text())
    assert (rep["noise"], rep["episodes"]) == ("none", 1)
