"""The realtime rehearsal study (issue 16 item 3): full V1 bins and an SB3
policy of each deployable id on the emulated cell on the wall clock
(``tightpack deploy --emulate --realtime``), at three network profiles,
each against the lockstep run of the same seed.

Usage::

    python scripts/realtime_rehearsal.py --out bench/results/realtime-rehearsal-2026-12-23 [--seeds 2] [--quick]

Profiles: ``clean`` (0.5 ms send jitter, no loss), ``loss5`` and
``loss20`` (the same jitter, 5 % / 20 % of the datagrams lost in each
direction: the ``[emulator] packet_loss`` knob). Jobs: V1 on the deploy
cell (``config/cell-deploy.toml``, 9 bars, low noise) for each profile and
seed; at ``clean`` also one episode of an SB3 policy of each deployable id:
the committed PPO policies of PackPlace-v0 and PackResidual-v0
(``policies/compare-2026-12-17``) and, for PackPrimitive-v1 and
PackMotion-v0 (no committed policy), a PPO policy trained here for a few
hundred steps (its only purpose is to run the deploy path with a real SB3
model; its packing result means nothing). Every realtime job runs at once
(a realtime run is mostly waiting: robot time is ~100x its compute); the
lockstep references run afterwards, two at a time. ``--quick``: 2 bars,
``clean`` and ``loss5``, one seed, V1 only (a few minutes).

Writes ``rehearsal.json`` (every report and the summary), ``README.md``
(tables, then ``FINDINGS.md`` of ``--out`` if there is one) and
``rehearsal.png`` into ``--out``; ``--render`` rewrites the last two from
the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CELL = ROOT / "config" / "cell-deploy.toml"
PROFILES = {
    "clean": {"jitter_ms": 0.5, "packet_loss": 0.0},
    "loss5": {"jitter_ms": 0.5, "packet_loss": 0.05},
    "loss20": {"jitter_ms": 0.5, "packet_loss": 0.20},
}
COMMITTED = ROOT / "policies" / "compare-2026-12-17"
SB3 = {
    "tightpack/PackPlace-v0": COMMITTED / "tightpack_PackPlace-v0_ppo_seed0" / "final_model.zip",
    "tightpack/PackResidual-v0": COMMITTED / "tightpack_PackResidual-v0_ppo_seed0" / "final_model.zip",
    "tightpack/PackPrimitive-v1": None,
    "tightpack/PackMotion-v0": None,
}
TINY_STEPS = {"tightpack/PackPrimitive-v1": 256, "tightpack/PackMotion-v0": 512}
ENV_KWARGS = {"image_size": 64}


def tightpack() -> list[str]:
    exe = Path(sys.executable).with_name("tightpack")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "tightpack.cli"]


def train_tiny(env_id: str, out: Path) -> Path:
    """A PPO policy of ``env_id`` after a few hundred steps (deploy-path
    check only)."""
    log = out / "policies"
    cmd = tightpack() + [
        "train",
        "--env",
        env_id,
        "--algo",
        "ppo",
        "--timesteps",
        str(TINY_STEPS[env_id]),
        "--n-envs",
        "2",
        "--seed",
        "0",
        "--log-dir",
        str(log),
        "--eval-freq",
        "1000000",
        "--checkpoint-freq",
        "1000000",
        "--no-progress",
    ]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return log / f"{env_id.replace('/', '_')}_ppo_seed0" / "final_model.zip"


def job_cmd(job: dict[str, Any], out: Path) -> list[str]:
    prof = PROFILES[job["profile"]]
    cmd = tightpack() + [
        "deploy",
        "--cell",
        str(CELL),
        "--emulate",
        "--seed",
        str(job["seed"]),
        "--noise",
        "low",
        "--count",
        str(job["count"]),
        "--jitter-ms",
        str(prof["jitter_ms"]),
        "--packet-loss",
        str(prof["packet_loss"]),
        "--json",
        str(out / "runs" / f"{job['name']}.json"),
        "--quiet",
    ]
    if job["realtime"]:
        cmd.append("--realtime")
    if job["env"] is None:
        cmd += ["--policy", "scripted-v1"]
    else:
        cmd += ["--policy", str(job["policy"]), "--env", job["env"], "--env-kwargs", json.dumps(ENV_KWARGS)]
    return cmd


def run_job(job: dict[str, Any], out: Path) -> dict[str, Any]:
    t0 = time.perf_counter()
    log = out / "runs" / f"{job['name']}.log"
    with log.open("w") as f:
        p = subprocess.run(job_cmd(job, out), cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)
    res: dict[str, Any] = {**job, "policy": str(job.get("policy")), "rc": p.returncode, "wall_s": time.perf_counter() - t0}
    path = out / "runs" / f"{job['name']}.json"
    if path.exists():
        res["report"] = json.loads(path.read_text())
    else:
        res["error"] = log.read_text()[-2000:]
    return res


def summary_row(r: dict[str, Any]) -> dict[str, Any]:
    rep = r.get("report")
    row: dict[str, Any] = {
        "name": r["name"],
        "what": r["env"] or "scripted-v1",
        "profile": r["profile"],
        "seed": r["seed"],
        "realtime": r["realtime"],
        "rc": r["rc"],
        "wall_s": round(r["wall_s"], 1),
    }
    if rep is None:
        lines = [x for x in r.get("error", "").splitlines() if x.strip()]
        row["error"] = lines[-1][-200:] if lines else f"exit status {r['rc']}"
        return row
    d = rep["deploy"][0] if isinstance(rep["deploy"], list) else rep["deploy"]
    row.update(
        slots_filled_rate=rep.get("slots_filled_rate", rep.get("slots_filled_mean")),
        volumetric_error_pct=rep.get("volumetric_error_pct"),
        failure_reason=d["failure_reason"],
        fault=None if d["fault"] is None else d["fault"]["kind"],
        robot_time_s=d["robot_time_s"],
    )
    rt = d.get("realtime")
    if rt:
        com = max(rt["commanding_cycles"], 1)
        row.update(
            cycles=rt["cycles"],
            commanding_cycles=rt["commanding_cycles"],
            missed_replies_commanding=rt["missed_replies_commanding"],
            missed_frac_commanding=rt["missed_replies_commanding"] / com,
            late_replies=rt["late_replies"],
            latency_p50_ms=rt["command_latency_ms"]["p50"],
            latency_p99_ms=rt["command_latency_ms"]["p99"],
            latency_max_ms=rt["command_latency_ms"]["max"],
            envelope_violations=rt["envelope_violations"] + rt["controller_refusals"],
            commanding_exits=rt["commanding_exits"],
            robot_overruns=rt["robot_overruns"],
            robot_wake_late_max_ms=rt["robot_wake_late_max_ms"],
        )
    return row


def short(err: str | None) -> str:
    """The gist of a run's error line (after the last 'error:')."""
    if not err:
        return "-"
    return err.split("error:")[-1].strip()[:90]


def fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    rt = [r for r in rows if r["realtime"]]
    ls = {(r["what"], r["profile"], r["seed"]): r for r in rows if not r["realtime"]}
    out = [
        "# Realtime rehearsal",
        "",
        f"Command: `{meta['command']}`  ",
        f"Commit {meta['commit']}, {meta['machine']}, {meta['date']}.  ",
        f"Cell `config/cell-deploy.toml`, {meta['count']} bars, noise low, send period 5 ms, "
        "jitter 0.5 ms (uniform after each boundary); `packet_loss` is per direction.",
        "",
        "## Realtime runs against the lockstep run of the same seed",
        "",
        "| run | profile | seed | slots (realtime) | slots (lockstep) | failure (realtime) | failure (lockstep) | robot time s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rt:
        l = ls.get((r["what"], r["profile"], r["seed"]), {})
        out.append(
            f"| {r['what']} | {r['profile']} | {r['seed']} | {fmt(r.get('slots_filled_rate'))} | "
            f"{fmt(l.get('slots_filled_rate'))} | {r.get('failure_reason') or short(r.get('error'))} | "
            f"{l.get('failure_reason') or short(l.get('error'))} | {fmt(r.get('robot_time_s'), 1)} |"
        )
    out += [
        "",
        "## Timing (realtime runs)",
        "",
        "| run | profile | seed | cycles (commanding) | missed replies, commanding | late | latency p50 / p99 / max ms "
        "| envelope violations | commanding exits | robot overruns (worst wake ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rt:
        if "cycles" not in r:
            out.append(f"| {r['what']} | {r['profile']} | {r['seed']} | no report (rc {r['rc']}) | | | | | | |")
            continue
        out.append(
            f"| {r['what']} | {r['profile']} | {r['seed']} | {r['cycles']} ({r['commanding_cycles']}) | "
            f"{r['missed_replies_commanding']} ({100 * r['missed_frac_commanding']:.2f} %) | {r['late_replies']} | "
            f"{r['latency_p50_ms']:.3f} / {r['latency_p99_ms']:.3f} / {r['latency_max_ms']:.3f} | "
            f"{r['envelope_violations']} | {r['commanding_exits']} | {r['robot_overruns']} ({r['robot_wake_late_max_ms']:.2f}) |"
        )
    return "\n".join(out) + "\n"


def findings(out: Path) -> str:
    """The hand-written reading of a run (``FINDINGS.md`` in ``--out``), kept
    below the tables when they are rendered again."""
    f = out / "FINDINGS.md"
    return "\n" + f.read_text() if f.exists() else ""


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rt = [r for r in rows if r["realtime"] and "cycles" in r]
    if not rt:
        return
    labels = [f"{r['what'].split('/')[-1]}\n{r['profile']} s{r['seed']}" for r in rt]
    fig, axes = plt.subplots(1, 3, figsize=(17, 4.5))
    x = range(len(rt))
    ax = axes[0]
    for key, lab in (("latency_p50_ms", "p50"), ("latency_p99_ms", "p99"), ("latency_max_ms", "max")):
        ax.plot(list(x), [r[key] for r in rt], "o", label=lab)
    ax.axhline(5.0, color="k", ls="--", lw=1, label="send period")
    ax.set_yscale("log")
    ax.set_ylabel("command latency (ms)")
    ax.set_xticks(list(x), labels, rotation=60, fontsize=7)
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.bar(list(x), [100 * r["missed_frac_commanding"] for r in rt], color="tab:orange")
    for lvl, lab in ((10, "GOOD limit"), (25, "POOR above")):
        ax.axhline(lvl, color="k", ls=":", lw=1)
        ax.text(len(rt) - 0.5, lvl, lab, fontsize=7, ha="right", va="bottom")
    ax.set_ylabel("missed replies while commanding (%)")
    ax.set_xticks(list(x), labels, rotation=60, fontsize=7)
    ax = axes[2]
    ls = {(r["what"], r["profile"], r["seed"]): r for r in rows if not r["realtime"]}
    w = 0.4
    ax.bar([i - w / 2 for i in x], [r.get("slots_filled_rate") or 0 for r in rt], w, label="realtime")
    ax.bar(
        [i + w / 2 for i in x],
        [(ls.get((r["what"], r["profile"], r["seed"])) or {}).get("slots_filled_rate") or 0 for r in rt],
        w,
        label="lockstep",
    )
    ax.set_ylabel("slots filled")
    ax.set_ylim(0, 1.05)
    ax.set_xticks(list(x), labels, rotation=60, fontsize=7)
    ax.legend(fontsize=8)
    fig.suptitle("Realtime rehearsal on the emulated cell (5 ms period)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", type=int, default=2, help="V1 seeds per profile (0, 1, ...)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--render", action="store_true", help="only rewrite README.md and the PNG from --out's rehearsal.json")
    args = ap.parse_args()
    out = Path(args.out)
    if args.render:
        doc = json.loads((out / "rehearsal.json").read_text())
        for r in doc["runs"]:
            # a run repeated by hand since (its command: `job_cmd`) replaces
            # the stored report
            p = out / "runs" / f"{r['name']}.json"
            if p.exists():
                r["report"] = json.loads(p.read_text())
                r.pop("error", None)
        rows = [summary_row(r) for r in doc["runs"]]
        doc["summary"] = rows
        (out / "rehearsal.json").write_text(json.dumps(doc, indent=1) + "\n")
        (out / "README.md").write_text(markdown(rows, doc["meta"]) + findings(out))
        plot(rows, out / "rehearsal.png")
        return 0
    (out / "runs").mkdir(parents=True, exist_ok=True)
    count = 2 if args.quick else 9
    profiles = ["clean", "loss5"] if args.quick else list(PROFILES)
    seeds = 1 if args.quick else args.seeds
    jobs: list[dict[str, Any]] = []
    for prof in profiles:
        for s in range(seeds):
            jobs.append({"name": f"v1-{prof}-s{s}", "env": None, "policy": None, "profile": prof, "seed": s, "count": count})
    if not args.quick:
        for env_id, pol in SB3.items():
            if pol is None:
                print(f"training a {TINY_STEPS[env_id]}-step PPO policy of {env_id} ...", file=sys.stderr, flush=True)
                pol = train_tiny(env_id, out)
            short = env_id.split("/")[-1]
            jobs.append({"name": f"{short}-clean-s0", "env": env_id, "policy": pol, "profile": "clean", "seed": 0, "count": count})
    realtime = [dict(j, realtime=True, name=j["name"] + "-rt") for j in jobs]
    lockstep = [dict(j, realtime=False, name=j["name"] + "-ls") for j in jobs]
    t0 = time.perf_counter()
    print(f"{len(realtime)} realtime runs at once ...", file=sys.stderr, flush=True)
    with ThreadPoolExecutor(len(realtime)) as ex:
        results = list(ex.map(lambda j: run_job(j, out), realtime))
    print(f"realtime done in {time.perf_counter() - t0:.0f} s; {len(lockstep)} lockstep runs ...", file=sys.stderr, flush=True)
    with ThreadPoolExecutor(2) as ex:
        results += list(ex.map(lambda j: run_job(j, out), lockstep))
    rows = [summary_row(r) for r in results]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    meta = {
        "command": "python scripts/realtime_rehearsal.py " + " ".join(sys.argv[1:]),
        "commit": commit,
        "machine": f"{os.cpu_count()} cores, {os.uname().sysname} {os.uname().release}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "count": count,
        "profiles": {p: PROFILES[p] for p in profiles},
        "wall_s": time.perf_counter() - t0,
    }
    (out / "rehearsal.json").write_text(json.dumps({"meta": meta, "summary": rows, "runs": results}, indent=1) + "\n")
    md = markdown(rows, meta)
    (out / "README.md").write_text(md + findings(out))
    plot(rows, out / "rehearsal.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
