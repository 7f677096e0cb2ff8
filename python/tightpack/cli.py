"""The ``tightpack`` command line.

Subcommands:

* ``envs`` — list the registered environment ids with their spaces.
* ``train`` — train PPO/SAC on an env id from a hyperparameter file
  (``[train]`` extra).
* ``eval`` — one evaluation for scripted and learned policies alike: the
  scripted pipeline (``--policy v1`` .. ``v5``, optionally recording every
  episode as MCAP) or a policy on an env id (``--env ID --policy
  scripted-v1 | random | zero | PATH.zip``), on the piles of seeds
  ``seed + k``, with the paper's metrics and 95 % intervals under the same
  keys (:mod:`tightpack.evaluation`). ``evaluate`` is its old spelling for
  env policies.
* ``replay`` — summarize an MCAP recording (``--summary``) and/or verify it
  by re-simulation (``--verify``: exit status 1 when the state diverges).
* ``deploy`` — run a scripted pipeline on the real cell (FRI client, SR300
  cameras) or, with ``--emulate``, on the emulated cell on loopback, with
  the same metrics JSON as ``eval``; with ``--env tightpack/PackPlace-v0
  --policy PATH.zip`` a trained SB3 policy, with the metrics JSON of
  ``evaluate`` plus ``deploy``.
* ``compare`` — train (or load) PPO/SAC policies and compare them with the
  id's scripted action and random actions on held-out seeds, with JSON,
  Markdown and plots (:mod:`tightpack.compare`; ``[train]`` extra).
* ``reproduce`` — the paper's simulated experiments (Figs. 8-10) with the
  paper's numbers beside ours and verdicts, on a process pool or Ray
  (:mod:`tightpack.reproduce`).
* ``bench`` — vector-env steps/s per id at several batch sizes, against the
  raw Rust batch (the Python overhead).
* ``soak`` — long vector-env runs of every id with autoresets (memory over
  time, non-finite values, reward bounds, determinism spot checks) and
  SIGKILL at random points of recording runs (:mod:`tightpack.soak`);
  exit status 1 when a contract fails.

Every error is one line on stderr naming the problem, with exit status 2
(argparse's convention): bad arguments (``tightpack eval: error: argument
--seed: ...``), and the package's errors (``TightpackError``: a bad config
field, a seed out of range, ...), a missing, unreadable or binary input file
and a missing optional package (``tightpack: error: ConfigError: ...``).
Choice names (noise levels, pipelines, algorithms, fault kinds) are
case-insensitive; a wrong one is listed with the allowed names.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import Any, Callable, NoReturn, Sequence

__all__ = ["main", "build_parser"]

#: ``--seed`` range (the package's: :mod:`tightpack.seeding`).
_SEED_BOUND = 2**63
#: Worker thread counts accepted by ``--threads`` (0 = all cores).
_MAX_THREADS = 1024


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``PROG: error: MESSAGE
    (see PROG --help)``) with exit status 2, without the usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def _one_line(text: str) -> str:
    return " ".join(part.strip() for part in str(text).strip().splitlines() if part.strip())


def _int_arg(lo: int, hi: int | None = None, what: str = "") -> Callable[[str], int]:
    """An argparse type: an integer in ``[lo, hi]`` (``hi`` None: no upper
    bound); the error names the range (``[0, 2**63)`` for the seeds)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < lo or (hi is not None and v > hi):
            if hi is None:
                allowed = f">= {lo}"
            elif hi + 1 in (2**32, 2**63):
                allowed = f"[{lo}, 2**{(hi + 1).bit_length() - 1})"
            else:
                allowed = f"[{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{v} is out of range: allowed {allowed}{what}")
        return v

    parse.__name__ = "integer"
    return parse


_seed_arg = _int_arg(0, _SEED_BOUND - 1)
_train_seed_arg = _int_arg(0, 2**32 - 1, " (numpy's global seed)")
_threads_arg = _int_arg(0, _MAX_THREADS, " (0 = all cores)")
_positive = _int_arg(1)
_non_negative = _int_arg(0)


def _choice(*names: str) -> Callable[[str], str]:
    """An argparse type for a case-insensitive choice among ``names``; the
    error lists them."""

    def parse(text: str) -> str:
        v = text.strip().lower()
        if v not in names:
            raise argparse.ArgumentTypeError(f"{text!r} is not one of {', '.join(names)} (any case)")
        return v

    parse.__name__ = "choice"
    return parse


_noise_arg = _choice("none", "low", "high")


def _positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{text} is out of range: allowed a finite number > 0")
    return v


def _policy_name(policy: str | None) -> str | None:
    """A policy name in canonical case: the pipelines, ``all``, ``random``,
    ``zero`` and the scripted baselines are case-insensitive; a path is kept."""
    if policy is None:
        return None
    known = ("v1", "v2", "v3", "v4", "v5", "all", "random", "zero", "scripted")
    low = policy.strip().lower()
    if low in known or low.startswith("scripted-v"):
        return low
    return policy


def _with_count(scenario: str | None, count: int) -> str:
    """The scenario TOML with its top-level ``count`` set to ``count``
    (``--count``): a ``count`` before the first table header is dropped and
    the new one goes first, where it cannot land in a ``[[mixed]]`` table."""
    lines = (scenario or "").splitlines()
    top = next((i for i, line in enumerate(lines) if line.lstrip().startswith("[")), len(lines))
    keep = [line for i, line in enumerate(lines) if i >= top or not re.match(r"\s*count\s*=", line)]
    return "\n".join([f"count = {count}", *keep]) + "\n"


def _read_text(path: str, flag: str) -> str:
    """The text of the input file ``path`` given as ``flag``; a missing,
    unreadable or binary file is a one-line error naming the flag."""
    from tightpack.errors import ConfigError, TightpackIOError

    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise TightpackIOError(f"{flag} {path}: no such file") from None
    except IsADirectoryError:
        raise TightpackIOError(f"{flag} {path}: is a directory, expected a TOML file") from None
    except OSError as e:
        raise TightpackIOError(f"{flag} {path}: cannot read it ({e.strerror or e})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{flag} {path}: not a UTF-8 text file (byte {e.start}); expected a TOML file") from None
    if "\x00" in text:
        raise ConfigError(f"{flag} {path}: a binary file (it contains NUL bytes); expected a TOML file")
    return text


def _json_arg(text: str) -> dict[str, Any]:
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not JSON: {e}") from e
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError("expected a JSON object")
    return v


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(str(x).rjust(w) if i else str(x).ljust(w) for i, (x, w) in enumerate(zip(r, widths))) for r in rows]
    return "\n".join([line, sep, *body])


def _cmd_envs(args: argparse.Namespace) -> int:
    from tightpack import _core

    for env_id in _core.env_ids():
        spec = _core.env_spec(env_id, json.dumps(args.env_kwargs))
        print(env_id)
        for f in spec["obs"]:
            print(f"  obs {f['name']:<12} {f['dtype']:<8} {tuple(f['shape'])}")
        print(f"  action {len(spec['action_low'])}: {', '.join(spec['action_names'])}")
        print(f"  step {spec['step_period_s']:.3f} s, limit {spec['max_episode_steps']} steps")
    return 0


def _default_hyperparams(algo: str) -> Path:
    # The defaults ship inside the package (tightpack/hyperparams/<algo>.yaml;
    # policies/hyperparams in the source tree links there), so training
    # works wherever the package is installed.
    from importlib.resources import files

    p = Path(str(files("tightpack") / "hyperparams" / f"{algo}.yaml"))
    if p.exists():
        return p
    from tightpack.errors import NotFoundError

    raise NotFoundError(f"no default hyperparameters for {algo!r} ({p} not found); pass --hyperparams FILE")


def _cmd_train(args: argparse.Namespace) -> int:
    from tightpack.train import load_hyperparams, train

    path = Path(args.hyperparams) if args.hyperparams else _default_hyperparams(args.algo)
    hp = load_hyperparams(path, args.env)
    if args.n_envs is not None:
        hp["n_envs"] = args.n_envs
    final = train(
        args.env,
        args.algo,
        hp,
        total_timesteps=args.timesteps,
        seed=args.seed,
        log_dir=args.log_dir,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        progress_bar=not args.no_progress,
        device=args.device,
        verbose=args.verbose,
    )
    print(f"saved {final}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    # the old spelling: a policy on an env id, through the one evaluation
    args.pipeline = None
    args.cell = args.scenario = args.count = args.record = None
    args.no_mask = args.per_episode = False
    args.threads = args.num_envs
    args.quiet = True
    return _cmd_eval(args)


def _rate(v: float) -> str:
    """Steps/s with two significant digits below 100 (a primitive-level
    step takes a fraction of a second)."""
    return f"{v:.0f}" if v >= 100 else f"{v:.2g}" if v >= 10 else f"{v:.2f}"


def _cmd_bench(args: argparse.Namespace) -> int:
    from tightpack import bench as B

    ids = args.env or None
    if args.vector_env_only:
        res = B.bench(
            ids,
            sizes=args.num_envs,
            steps=args.steps,
            threads=args.threads,
            env_kwargs=args.env_kwargs,
            event_steps=args.event_steps,
            reps=args.reps,
        )
        rows = [
            [
                r["env_id"],
                str(r["num_envs"]),
                str(r["threads"]),
                _rate(r["python_steps_per_s"]),
                _rate(r["rust_steps_per_s"]),
                f"{100.0 * r['python_overhead']:.1f}%",
            ]
            for r in res["results"]
        ]
        print(_table(rows, ["env", "N", "threads", "vec env steps/s", "raw Rust steps/s", "Python overhead"]))
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=2))
        return 0

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"[bench] {msg}", file=sys.stderr, flush=True)

    report = B.run(quick=args.quick, peers=args.peers, env_ids=ids, v1_episodes=args.v1_episodes, progress=say)
    md = B.markdown(report)
    print(md)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    if args.markdown:
        Path(args.markdown).write_text(md)
    return 0


def _cmd_soak(args: argparse.Namespace) -> int:
    from tightpack import soak as S
    from tightpack.errors import ConfigError

    if args.resume and not args.out:
        raise ConfigError("--resume needs --out (the folder of soak.partial.json)")
    parts = ("soak", "crash") if args.part == "all" else (args.part,)
    report = S.run(
        quick=args.quick,
        motion_steps=args.motion_steps,
        event_steps=args.event_steps,
        num_envs=args.num_envs,
        threads=args.threads,
        seed=args.seed,
        kills=args.kills,
        parts=parts,
        show=not args.quiet,
        checkpoint=Path(args.out) / "soak.partial.json" if args.out else None,
        resume=args.resume,
    )
    print(S.markdown(report))
    if args.out:
        for f in S.write_report(report, args.out):
            print(f"wrote {f}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    return 0 if report["ok"] else 1


def _cmd_compare(args: argparse.Namespace) -> int:
    from tightpack import compare as C

    envs = [e if "/" in e else f"tightpack/{e}" for e in (args.env or C.DEFAULT_ENVS)]
    out = Path(args.out)
    doc = C.compare(
        out=out,
        envs=envs,
        algos=args.algo or list(C.DEFAULT_ALGOS),
        noises=args.noise,
        train_noise=args.train_noise,
        episodes=args.episodes,
        seed=args.seed,
        timesteps=args.timesteps,
        budget_min=args.budget_min,
        quick=args.quick,
        load=args.load,
        workers=args.workers,
        progress=not args.quiet,
        say=(lambda m: None) if args.quiet else (lambda m: print(f"[compare] {m}", file=sys.stderr, flush=True)),
        command="tightpack " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["compare"] else "tightpack compare",
    )
    print((out / "compare.md").read_text())
    for v in doc["verdicts"]:
        print(f"{v['env_id']} {v['algo']} noise {v['noise']}: {v['verdict']}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from tightpack import reproduce as R

    def verdicts(doc: dict[str, Any], out: Path) -> int:
        for name, fig in doc["figures"].items():
            for v in fig["verdicts"]:
                print(f"{name}: {v['verdict']}: {v['claim']} ({v['ours']})")
        print(f"wrote {out / 'report.md'}, {out / 'reproduce.json'} and the figures' PNGs")
        return 0

    if args.reanalyse:
        doc = R.reanalyse(args.reanalyse, args.out)
        return verdicts(doc, Path(args.out) if args.out else Path(args.reanalyse).parent)
    cell = _read_text(args.cell, "--cell") if args.cell else None
    out = Path(args.out or "reproduce")
    argv = sys.argv[1:] if sys.argv[1:2] == ["reproduce"] else ["reproduce"]
    doc = R.reproduce(
        out,
        quick=args.quick,
        piles=args.piles,
        ablation_piles=args.ablation_piles,
        seed=args.seed,
        workers=args.workers or (os.cpu_count() or 1),
        ray=args.ray,
        cell_toml=cell,
        progress=not args.quiet,
        command="tightpack " + " ".join(argv),
        reuse=args.reuse,
        rerun_failures=args.rerun_if_failure,
        rerun_jobs=args.rerun_if_job,
    )
    return verdicts(doc, out)


def _cmd_eval(args: argparse.Namespace) -> int:
    from tightpack import evaluation as E
    from tightpack.errors import ConfigError

    args.policy = _policy_name(args.policy)
    policy = args.policy or args.pipeline or "v1"
    if args.pipeline and args.policy and args.pipeline != args.policy:
        raise ConfigError(f"--pipeline {args.pipeline} and --policy {args.policy}: give one")
    cell = _read_text(args.cell, "--cell") if args.cell else None
    scenario = _read_text(args.scenario, "--scenario") if args.scenario else None
    if args.count is not None:
        scenario = _with_count(scenario, args.count)
    policies = list(E.PIPELINES) if policy == "all" else [policy]
    reports = []
    for pl in policies:
        if not args.quiet:
            where = args.env or "the pipeline"
            print(f"tightpack eval: {pl} on {where}, {args.episodes} episodes, noise {args.noise} ...", file=sys.stderr, flush=True)
        if pl in E.PIPELINES:
            if args.env:
                raise ConfigError(f"--policy {pl} is a pipeline; --env takes scripted-v1, random, zero or a model zip")
            record = str(Path(args.record) / pl) if args.record else None
            records, rep, table = E.run_pipeline_episodes(
                pl,
                noise=args.noise,
                episodes=args.episodes,
                seed=args.seed,
                threads=args.threads,
                cell_toml=cell,
                scenario_toml=scenario,
                record=record,
                mask=not args.no_mask,
            )
            out = E.summarize(records, policy=pl, env_id=None, noise=args.noise, seed=args.seed)
            # the pipeline's own report keys stay (failures, picks, robot time)
            for k in ("failures", "picks_per_transfer", "robot_time_s_per_bin", "wall_time_s_per_bin", "pipeline"):
                out[k] = rep.get(k)
            print(table)
            if record:
                print(f"recordings: {record}/episode_*.mcap")
        else:
            out = E.evaluate(
                pl,
                env_id=args.env,
                noise=args.noise,
                episodes=args.episodes,
                seed=args.seed,
                workers=max(1, args.threads or 2),
                env_kwargs=args.env_kwargs,
                cell_toml=cell,
                scenario_toml=scenario,
                progress=not args.quiet and sys.stderr.isatty(),
            )
        if not args.per_episode:
            out.pop("per_episode", None)
        reports.append(out)
    print(E.markdown_table(reports))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(reports[0] if len(reports) == 1 else reports, indent=2))
        print(f"metrics: {args.json}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from tightpack import _core

    if args.summary or not args.verify:
        print(_core.recording_summary(args.file))
    if args.verify:
        ok, report = _core.verify_recording(args.file)
        print(report, end="" if report.endswith("\n") else "\n")
        return 0 if ok else 1
    return 0


_FAULTS = ("safety_stop", "vacuum_lost", "disconnect")


def _fault_arg(text: str) -> dict[str, Any]:
    """``KIND@HELD_CYCLES`` (after a part was held that long) or
    ``KIND@cycle=N``."""
    kind, _, when = text.partition("@")
    kind = kind.strip().lower()
    if kind not in _FAULTS:
        raise argparse.ArgumentTypeError(f"fault `{kind}`, allowed {', '.join(_FAULTS)}")
    try:
        if when.startswith("cycle="):
            trigger: dict[str, int] = {"at_cycle": int(when[6:])}
        else:
            trigger = {"held_for": int(when or "200")}
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"`{text}`: expected KIND@N or KIND@cycle=N") from e
    if next(iter(trigger.values())) < 0:
        raise argparse.ArgumentTypeError(f"`{text}`: cycles must be >= 0")
    return {"fault": kind, "trigger": trigger}


def _cmd_deploy(args: argparse.Namespace) -> int:
    from tightpack import _core

    args.policy = _policy_name(args.policy)
    cell = _read_text(args.cell, "--cell")
    hardware = _read_text(args.hardware, "--hardware") if args.hardware else None
    scenario = _read_text(args.scenario, "--scenario") if args.scenario else None
    if args.count is not None:
        scenario = _with_count(scenario, args.count)
    emulator = _emulator_overrides(args)
    camera = None
    if not args.emulate:
        if args.inject:
            from tightpack.errors import ConfigError

            raise ConfigError("--inject needs --emulate (faults are injected by the robot emulator)")
        if not args.camera_calibration:
            from tightpack.errors import ConfigError

            raise ConfigError("the real cell needs --camera-calibration FILE (or --emulate)")
        from tightpack.hardware import SR300Cameras

        camera = SR300Cameras.open(args.camera_calibration)
    faults = json.dumps(args.inject) if args.inject else None
    if not args.quiet:
        where = ("realtime " if emulator.get("realtime") else "") + "emulated cell" if args.emulate else "robot"
        print(f"tightpack deploy: {args.policy} on the {where}{' (dry run)' if args.dry_run else ''} ...", file=sys.stderr, flush=True)
    if args.env or args.policy.endswith(".zip"):
        return _deploy_env_policy(args, cell, hardware, scenario, camera, faults, emulator)
    text = _core.deploy_policy(
        args.policy,
        cell,
        hardware,
        scenario,
        args.seed,
        args.noise,
        args.dry_run,
        args.record,
        args.emulate,
        camera,
        faults,
        json.dumps(emulator) if emulator else None,
    )
    rep = json.loads(text)
    d = rep["deploy"]
    ep = rep["per_episode"][0]["metrics"]
    rows = [
        ["mode", d["mode"] + (" (dry run)" if d["dry_run"] else "")],
        ["completed", str(d["completed"])],
        ["failure_reason", str(d["failure_reason"])],
        ["slots_filled", f"{ep['slots_filled']}/{ep['num_slots']}" if d["ground_truth_metrics"] else "n/a (no ground truth)"],
        ["volumetric_error_pct", f"{rep['volumetric_error_pct']:.2f}"],
        ["robot_time_s", f"{d['robot_time_s']:.1f}"],
        ["motions", str(d["motions"])],
    ]
    rows += _realtime_rows(d.get("realtime"))
    print(_table(rows, ["deploy", "value"]))
    print(d["note"])
    if d["recording"]:
        print(f"recording: {d['recording']}")
    if not args.per_episode:
        rep.pop("per_episode", None)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rep, indent=2))
        print(f"metrics: {args.json}")
    return 0 if d["fault"] is None else 3


def _emulator_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The ``[emulator]`` fields the deploy flags set (``--realtime``,
    ``--jitter-ms``, ``--packet-loss``); they need ``--emulate``."""
    from tightpack.errors import ConfigError

    over: dict[str, Any] = {}
    if args.realtime:
        over["realtime"] = True
    if args.jitter_ms is not None:
        over["jitter_ms"] = args.jitter_ms
    if args.packet_loss is not None:
        over["packet_loss"] = args.packet_loss
    if over and not args.emulate:
        raise ConfigError("--realtime, --jitter-ms and --packet-loss need --emulate (settings of the emulated cell)")
    return over


def _realtime_rows(rt: dict[str, Any] | None) -> list[list[str]]:
    """The realtime rehearsal's figures as table rows (none without it)."""
    if not rt:
        return []
    lat = rt["command_latency_ms"]
    return [
        ["realtime cycles", f"{rt['cycles']} ({rt['commanding_cycles']} commanding)"],
        ["missed replies", f"{rt['missed_replies']} ({rt['missed_replies_commanding']} commanding, {rt['late_replies']} late)"],
        ["command latency ms", f"p50 {lat['p50']:.3f}, p99 {lat['p99']:.3f}, max {lat['max']:.3f}"],
        ["envelope violations", str(rt["envelope_violations"] + rt["controller_refusals"])],
        ["commanding exits", str(rt["commanding_exits"])],
        ["robot thread overruns", f"{rt['robot_overruns']} (worst wake {rt['robot_wake_late_max_ms']:.2f} ms)"],
    ]


def _deploy_env_policy(
    args: argparse.Namespace,
    cell: str,
    hardware: str | None,
    scenario: str | None,
    camera: Any,
    faults: str | None,
    emulator: dict[str, Any] | None = None,
) -> int:
    """``tightpack deploy --policy PATH.zip --env ID``: a learned policy (or
    ``scripted-v1``, the id's baseline) in an env id's action space on the
    cell; the report has the keys of ``tightpack evaluate`` plus ``deploy``."""
    from tightpack.errors import ConfigError
    from tightpack.hardware.policy import DEPLOYABLE_ENV_IDS, deploy_policy_env

    if not args.env:
        raise ConfigError(f"--policy {args.policy} needs --env (one of {', '.join(DEPLOYABLE_ENV_IDS)})")
    res = deploy_policy_env(
        args.env,
        args.policy,
        cell_toml=cell,
        hardware_toml=hardware,
        scenario_toml=scenario,
        seed=args.seed,
        episodes=args.episodes,
        noise=args.noise,
        dry_run=args.dry_run,
        record_dir=args.record,
        emulate=args.emulate,
        camera=camera,
        faults_json=faults,
        env_kwargs=args.env_kwargs,
        emulator=emulator or None,
    )
    d0 = res["deploy"][0]
    rows = [
        ["mode", d0["mode"] + (" (dry run)" if d0["dry_run"] else "")],
        ["episodes", str(res["episodes"])],
        ["mean_return", f"{res['mean_return']:.3f} ± {res['std_return']:.3f}"],
        ["mean_length", f"{res['mean_length']:.1f}"],
        ["success_rate", f"{res['success_rate']:.3f}"],
        ["slots_filled_mean", f"{res['slots_filled_mean']:.2f}" if d0["ground_truth_metrics"] else "n/a (no ground truth)"],
        ["failure_reason", ", ".join(str(d["failure_reason"]) for d in res["deploy"])],
        ["robot_time_s", f"{sum(d['robot_time_s'] for d in res['deploy']):.1f}"],
    ]
    rows += _realtime_rows(d0.get("realtime"))
    print(f"{res['env_id']}  policy={res['policy']}  seed={res['seed']}")
    print(_table(rows, ["deploy", "value"]))
    print(d0["note"])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2))
        print(f"metrics: {args.json}")
    return 0 if all(d["fault"] is None for d in res["deploy"]) else 3


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tightpack``."""
    from tightpack import __version__

    p = _Parser(prog="tightpack", description="Robot tight-packing environments and tools.")
    p.add_argument("--version", action="version", version=f"tightpack {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("envs", help="list environment ids and their spaces")
    e.add_argument("--env-kwargs", type=_json_arg, default={}, help="JSON object of env options")
    e.set_defaults(func=_cmd_envs)

    t = sub.add_parser("train", help="train an SB3 policy (needs the [train] extra)")
    t.add_argument("--env", required=True, help="environment id")
    t.add_argument("--algo", type=_choice("ppo", "sac"), default="ppo", help="ppo or sac")
    t.add_argument("--hyperparams", help="YAML file (default: the package's tightpack/hyperparams/ALGO.yaml)")
    t.add_argument("--timesteps", type=_positive, help="total timesteps (default from the file)")
    t.add_argument("--seed", type=_train_seed_arg, default=0, help="in [0, 2**32)")
    t.add_argument("--n-envs", type=_positive)
    t.add_argument("--log-dir", default="runs")
    t.add_argument("--eval-freq", type=_positive, default=10_000)
    t.add_argument("--eval-episodes", type=_positive, default=5)
    t.add_argument("--checkpoint-freq", type=_positive, default=50_000)
    t.add_argument("--device", default="auto")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--verbose", type=_non_negative, default=0)
    t.set_defaults(func=_cmd_train)

    v = sub.add_parser("evaluate", help="the old spelling of `eval --env ID --policy P`")
    v.add_argument("--env", required=True)
    v.add_argument("--policy", default="random", help="random, zero, scripted-v1 (alias scripted) or PATH.zip")
    v.add_argument("--episodes", type=_positive, default=10)
    v.add_argument("--seed", type=_seed_arg, default=0, help="in [0, 2**63); episode k uses seed + k")
    v.add_argument("--noise", type=_noise_arg, default="low", help="none, low or high")
    v.add_argument("--num-envs", type=_int_arg(1, _MAX_THREADS), default=2, help="worker environments (threads)")
    v.add_argument("--env-kwargs", type=_json_arg, default={})
    v.add_argument("--json", help="write the metrics to this file")
    v.set_defaults(func=_cmd_evaluate)

    ev = sub.add_parser(
        "eval",
        help="evaluate a scripted pipeline (v1-v5) or a policy on an env id with the paper's metrics",
    )
    ev.add_argument(
        "--policy",
        help="v1..v5 or all (the scripted pipelines); with --env: scripted-v1 (the id's scripted action), "
        "random, zero or PATH.zip (default v1)",
    )
    ev.add_argument(
        "--pipeline", type=_choice("v1", "v2", "v3", "v4", "v5", "all"), help="the old spelling of --policy v1..v5"
    )
    ev.add_argument("--env", help="environment id for a policy that is not a pipeline")
    ev.add_argument("--env-kwargs", type=_json_arg, default={}, help="JSON object of env options (with --env)")
    ev.add_argument("--episodes", type=_positive, default=20)
    ev.add_argument("--seed", type=_seed_arg, default=0, help="base seed in [0, 2**63); episode k uses seed + k")
    ev.add_argument("--noise", type=_noise_arg, default="low", help="Sec. VI-E noise level: none, low or high")
    ev.add_argument("--scenario", help="scenario TOML file (default: 9 soap bars, 3x3 grid; pipelines)")
    ev.add_argument("--cell", help="cell TOML file (default: config/cell.toml; pipelines)")
    ev.add_argument("--count", type=_positive, help="override the scenario's object count (pipelines)")
    ev.add_argument(
        "--threads", type=_threads_arg, default=0, help="worker threads in [0, 1024] (0 = all cores; env policies: 2)"
    )
    ev.add_argument("--no-mask", action="store_true", help="geometric segmentation instead of the renderer's mask")
    ev.add_argument("--record", help="folder for one MCAP recording per episode (pipelines)")
    ev.add_argument("--json", help="write the report to this file")
    ev.add_argument("--per-episode", action="store_true", help="keep per-episode results in the JSON")
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=_cmd_eval)

    rp = sub.add_parser("replay", help="summarize an MCAP recording or verify it by re-simulation")
    rp.add_argument("file")
    rp.add_argument("--summary", action="store_true", help="print what is in the file (the default without --verify)")
    rp.add_argument(
        "--verify",
        action="store_true",
        help="re-simulate from the recorded config, seed and commands and compare the state bit for bit "
        "(exit status 1 naming the first diverging tick when it differs)",
    )
    rp.set_defaults(func=_cmd_replay)

    dp = sub.add_parser("deploy", help="run a policy on the real cell, or on the emulated one (--emulate)")
    dp.add_argument("--cell", required=True, help="cell TOML file (may carry a [hardware] section)")
    dp.add_argument("--hardware", help="hardware settings TOML (default: the cell's [hardware], else config/hardware.toml's defaults)")
    dp.add_argument(
        "--policy",
        required=True,
        help="scripted-v1 .. scripted-v5 (the pipeline), or with --env: PATH.zip (an SB3 policy) or scripted-v1 (the id's baseline)",
    )
    dp.add_argument("--env", help="env id of a learned policy's action space (tightpack/PackPlace-v0, PackResidual-v0, PackPrimitive-v1)")
    dp.add_argument("--env-kwargs", type=_json_arg, default={}, help="with --env: the training's env options (JSON; image_size, ...)")
    dp.add_argument("--episodes", type=_positive, default=1, help="with --env: episodes (seeds seed, seed+1, ...)")
    dp.add_argument("--scenario", help="scenario TOML file (object, count, target; in emulation also the pile)")
    dp.add_argument("--count", type=_positive, help="override the scenario's object count")
    dp.add_argument(
        "--seed", type=_seed_arg, default=0, help="in [0, 2**63): the pile in emulation; the pipeline's own noise"
    )
    dp.add_argument(
        "--noise", type=_noise_arg, default="none", help="injected perception noise (Sec. VI-E): none, low or high"
    )
    dp.add_argument("--dry-run", action="store_true", help="plan and record every motion, never move or switch the valve")
    dp.add_argument("--record", help="folder for the MCAP recording and the FRI cycle log")
    dp.add_argument("--emulate", action="store_true", help="the emulated cell on loopback (FRI emulator driving the simulator)")
    dp.add_argument(
        "--realtime",
        action="store_true",
        help="with --emulate: the realtime rehearsal (client and robot on the wall clock, as on the real cell; "
        "reports missed replies, command latency, envelope violations)",
    )
    dp.add_argument("--jitter-ms", type=float, help="with --emulate: send-time jitter of the emulated robot (ms, [0, period))")
    dp.add_argument("--packet-loss", type=float, help="with --emulate: probability a datagram is lost, each direction, [0, 0.5]")
    dp.add_argument("--inject", action="append", type=_fault_arg, metavar="KIND@N", help="emulation: inject safety_stop, vacuum_lost or disconnect once a part was held N cycles (KIND@cycle=N: at cycle N); repeatable")
    dp.add_argument("--camera-calibration", help="real cell: the SR300 calibration JSON (tightpack.hardware.CellCalibration)")
    dp.add_argument("--json", help="write the report to this file")
    dp.add_argument("--per-episode", action="store_true", help="keep the per-episode results in the JSON")
    dp.add_argument("--quiet", action="store_true")
    dp.set_defaults(func=_cmd_deploy)

    cp = sub.add_parser(
        "compare",
        help="train (or load) SB3 policies and compare them with the scripted action and random on held-out seeds",
        description="See tightpack.compare: PPO and SAC on PackPlace-v0 and PackResidual-v0 by default, evaluated "
        "on held-out piles at each noise level against the id's scripted action and random actions; writes "
        "compare.json, compare.md, learning_curves.png, metrics.png and the runs under --out.",
    )
    cp.add_argument("--quick", action="store_true", help="a smoke run for CI (two bars, ~100 steps, 2 episodes)")
    cp.add_argument("--out", default="compare", help="output folder (default ./compare)")
    cp.add_argument("--env", action="append", help="env id (repeatable; default PackPlace-v0, PackResidual-v0)")
    cp.add_argument(
        "--algo", action="append", type=_choice("ppo", "sac"), help="ppo or sac, repeatable (default ppo and sac)"
    )
    cp.add_argument("--noise", nargs="+", type=_noise_arg, default=["low", "high"], help="evaluation noise levels")
    cp.add_argument(
        "--train-noise", type=_noise_arg, default="high", help="noise level of the training envs (default high)"
    )
    cp.add_argument("--episodes", type=_positive, default=20, help="held-out episodes per policy and noise level")
    cp.add_argument("--seed", type=_train_seed_arg, default=0, help="training seed in [0, 2**32)")
    cp.add_argument("--timesteps", type=_positive, help="training steps per run (default: the hyperparameter file's)")
    cp.add_argument(
        "--budget-min", type=_positive_float, help="wall-time budget of all training runs together (minutes)"
    )
    cp.add_argument("--load", help="evaluate the runs of an earlier compare (its runs/ folder) instead of training")
    cp.add_argument("--workers", type=_int_arg(1, _MAX_THREADS), default=2, help="evaluation worker threads")
    cp.add_argument("--quiet", action="store_true", help="no progress bars or lines")
    cp.set_defaults(func=_cmd_compare)

    rr = sub.add_parser(
        "reproduce",
        help="the paper's simulated experiments (Figs. 8-10) with verdicts, plots and JSON; local pool or Ray",
        description="See tightpack.reproduce: Fig. 8 (V1-V5 at noise none, low, high), Fig. 9 (ADAPTIVEPUSH "
        "against the constant-displacement baseline, the expansion eps, the pre-push raise h) and Fig. 10 (V1 "
        "against V2, ADI per placed object, corrections per placement), each number with a 95 %% interval over "
        "piles beside the paper's and a verdict. Writes report.md, reproduce.json, fig8.png, fig9.png, "
        "fig10.png into --out. Every bin is an independent job: the results are the same bit for bit serially, "
        "on a process pool (--workers) or on Ray (--ray).",
    )
    rr.add_argument("--quick", action="store_true", help="one pile per setting (the CI scale, a few minutes)")
    rr.add_argument("--out", help="output folder (default ./reproduce; with --reanalyse the file's folder)")
    rr.add_argument(
        "--reanalyse", metavar="REPRODUCE_JSON",
        help="analyse the records of a saved reproduce.json again and rewrite its report (no bin reruns)",
    )
    rr.add_argument(
        "--ray",
        metavar="local|ADDRESS",
        help="run the bins as Ray tasks: 'local' starts a local Ray runtime, else a cluster address "
        "(host:port); needs pip install 'tightpack[ray]'",
    )
    rr.add_argument(
        "--workers", type=_int_arg(0, _MAX_THREADS), default=0,
        help="local processes (default 0 = all cores); with --ray local, the CPUs Ray may use",
    )
    rr.add_argument("--piles", type=_positive, help="piles per version and noise for Figs. 8 and 10 (default 100, quick 1)")
    rr.add_argument("--ablation-piles", type=_positive, help="piles per Fig. 9 setting (default 20, quick 1)")
    rr.add_argument("--seed", type=_seed_arg, default=0, help="first pile's seed")
    rr.add_argument("--cell", help="cell TOML (default: the built-in default cell)")
    rr.add_argument("--quiet", action="store_true", help="no progress bar")
    rr.add_argument(
        "--reuse", metavar="FILE",
        help="a reproduce.json made by this version: its records of the same jobs are kept, only the rest run",
    )
    rr.add_argument(
        "--rerun-if-failure", metavar="NAME", action="append", default=[],
        help="with --reuse: saved records that count this failure (NAME, e.g. double_lift) or count it at least K "
        "times (NAME>=K, e.g. push_toppled>=2) run again, for code that changed only after it (repeatable)",
    )
    rr.add_argument(
        "--rerun-if-job", metavar="FIELD=VALUE[,...]", action="append", default=[],
        help="with --reuse: saved records whose job has every FIELD=VALUE given (version, noise, seed, cell or an "
        "ablation field, 'none' when unset; e.g. version=v2,constant_push_m=none) run again, for code that changed "
        "what those jobs do (repeatable: any entry)",
    )
    rr.set_defaults(func=_cmd_reproduce)

    b = sub.add_parser(
        "bench",
        help="every performance figure: soap-bin scene, depth, vector envs, V1 bin, memory (+ peers)",
        description="Every figure of issue 5 in one run (see tightpack.bench): the soap-bin scene's S, A, B, C, D "
        "(sleeping off and on), depth fps with the noise model, vector-env steps/s for every id at N = 1, 16, 64 "
        "with 1 and 2 threads and the Python overhead, the wall time of a full V1 bin on one thread, memory per env; "
        "with --peers the same scene in PyBullet and MuJoCo and the ratios; then the targets table.",
    )
    b.add_argument("--quick", action="store_true", help="a short run for CI (under a minute in a release build)")
    b.add_argument("--peers", action="store_true", help="also run PyBullet and MuJoCo (the .[peers] extra)")
    b.add_argument("--env", action="append", help="env id (repeatable; default all)")
    b.add_argument("--v1-episodes", type=_positive, help="V1 bins to time (default 5, quick 1)")
    b.add_argument("--json", help="write the report to this file")
    b.add_argument("--markdown", help="write the markdown tables to this file")
    b.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    b.add_argument(
        "--vector-env-only", action="store_true", help="only the vector-env table, with the options below"
    )
    b.add_argument("--num-envs", type=_positive, nargs="+", default=[1, 16, 64])
    b.add_argument("--steps", type=_positive, default=50, help="steps per measurement")
    b.add_argument(
        "--threads", type=_threads_arg, nargs="+", default=[1, 2], help="rayon threads in [0, 1024] (0 = all cores)"
    )
    b.add_argument(
        "--event-steps", type=_positive, default=2, help="steps per measurement of the ids whose step is a whole primitive"
    )
    b.add_argument("--reps", type=_positive, default=3, help="timed repetitions per measurement")
    b.add_argument("--env-kwargs", type=_json_arg, default={})
    b.set_defaults(func=_cmd_bench)

    sk = sub.add_parser(
        "soak",
        help="long runs of every id (memory, NaN, reward bounds, determinism) and SIGKILL crash safety",
        description="Soak (see tightpack.soak): 10^6 PackMotion-v0 steps and 10^4 steps of each primitive-level "
        "id in vector envs with autoresets, each id in a fresh interpreter: RSS over time (growth after warm-up "
        "under 2 %%), non-finite or out-of-space observation values, rewards outside the id's declared range, "
        "sampled episodes rerun from their seeds bit for bit. Crash: SIGKILL at random points of "
        "`tightpack eval --record` and of a recorded vector-env rollout; finished files must equal the "
        "reference run's byte for byte, the interrupted one must read as an exact prefix. Exit status 1 when "
        "a contract fails.",
    )
    sk.add_argument("--quick", action="store_true", help="the CI scale (about a minute)")
    sk.add_argument("--part", type=_choice("soak", "crash", "all"), default="all")
    sk.add_argument("--motion-steps", type=_positive, help="PackMotion-v0 env steps (default 10^6; quick 2400)")
    sk.add_argument("--event-steps", type=_positive, help="env steps of each primitive-level id (default 10^4; quick 64)")
    sk.add_argument("--num-envs", type=_positive, default=16, help="vector env size (quick: 8 motion, 4 others)")
    sk.add_argument("--threads", type=_threads_arg, default=2, help="rayon threads in [0, 1024] (0 = all cores)")
    sk.add_argument("--seed", type=_seed_arg, default=0)
    sk.add_argument("--kills", type=_positive, help="SIGKILLs of each recording run (default 100; quick 3)")
    sk.add_argument(
        "--out",
        help="folder for soak.json, soak.md and soak-rss.png; soak.partial.json there holds what has finished, "
        "written as each id and the crash part end",
    )
    sk.add_argument(
        "--resume",
        action="store_true",
        help="with --out: keep what soak.partial.json there finished (same settings) and run only the rest",
    )
    sk.add_argument("--json", help="write the report to this file")
    sk.add_argument("--quiet", action="store_true", help="no progress bars")
    sk.set_defaults(func=_cmd_soak)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tightpack`` console script."""
    from tightpack.errors import TightpackError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except TightpackError as e:
        return _fail(f"{type(e).__name__}: {e}")
    except ModuleNotFoundError as e:
        extra = {"stable_baselines3": "train", "torch": "train", "yaml": "train", "pyrealsense2": "hardware"}
        hint = f" (pip install 'tightpack[{extra[e.name]}]')" if e.name in extra else ""
        return _fail(f"this command needs the Python package {e.name!r}, which is not installed{hint}")
    except OSError as e:
        # reading or writing a file the command was given (--json, --record, a model zip ...)
        where = f"{e.filename}: " if e.filename else ""
        return _fail(f"{type(e).__name__}: {where}{e.strerror or e}")


def _fail(message: str) -> int:
    """Print ``message`` as the one error line; the exit status 2."""
    print(f"tightpack: error: {_one_line(message)}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
