"""Learned against scripted on one table: ``tightpack compare``.

For each env id (default ``PackPlace-v0`` and ``PackResidual-v0``) and each
algorithm (default PPO and SAC) a policy is trained with the shipped
hyperparameters (``tightpack/hyperparams/<algo>.yaml``; ``--timesteps`` and
``--budget-min`` cut the run short), or loaded from an earlier run
(``--load``). Each trained policy, the id's scripted action (``scripted-v1``:
V2's own placement plan for ``PackPlace-v0``, the zero residual, i.e. V1, for
``PackResidual-v0``) and uniformly random actions are then evaluated with
:func:`tightpack.evaluation.evaluate` on **held-out seeds** (episode ``k`` on
the pile of ``HELDOUT_SEED + k``; training uses ``seed`` and its evaluation
callback ``seed + 1_000_003``: the evaluation piles are never trained or
tuned on) at every noise level asked for. Written to ``--out``:

* ``compare.json`` — the command, the configuration, every report (the
  paper's metrics with 95 % intervals over episodes), the learning curves and
  the verdicts;
* ``compare.md`` — one table per env id and noise level, the verdicts;
* ``learning_curves.png`` — the evaluation callback's mean return against
  timesteps per algorithm (95 % band over its episodes), the scripted and
  random returns on the held-out seeds as lines;
* ``metrics.png`` — bars of slots filled, volumetric error, recall@5mm and
  ADI per policy with 95 % intervals, per env id and noise level;
* ``runs/`` — the trained policies (``final_model.zip``, ``best/``,
  ``vecnormalize.pkl``, ``config.json`` with the seed and hyperparameters,
  TensorBoard logs), as ``tightpack train`` writes them.

The verdict of a learned policy (issue goal): it **beats** the scripted
action at a noise level when its mean volumetric error is lower and its mean
recall@5mm higher, with no more push length per placement
(``push_mm_per_placement``); ``clearly`` when the volumetric-error and
recall intervals do not overlap.
Anything else is reported as it is.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

__all__ = ["HELDOUT_SEED", "DEFAULT_ENVS", "DEFAULT_ALGOS", "QUICK", "compare", "verdict", "write_report"]

#: First evaluation seed (far from every training seed).
HELDOUT_SEED = 7_000_000

#: The ids and algorithms compared by default.
DEFAULT_ENVS: tuple[str, ...] = ("tightpack/PackPlace-v0", "tightpack/PackResidual-v0")
DEFAULT_ALGOS: tuple[str, ...] = ("ppo", "sac")

#: ``--quick``: two bars, small images, a few hundred steps, two episodes,
#: one noise level (minutes, for CI). Not a result.
QUICK: dict[str, Any] = {
    "env_kwargs": {"scenario": {"count": 2}, "image_size": 40},
    "timesteps": 128,
    "episodes": 2,
    "noises": ("low",),
    "n_envs": 2,
}

#: The metrics the comparison plots and judges (report keys).
PLOT_KEYS: tuple[tuple[str, str], ...] = (
    ("slots_filled_rate", "slots filled"),
    ("volumetric_error_pct", "vol. error %"),
    ("recall_5mm", "recall@5mm"),
    ("adi_mm_mean", "ADI mm"),
)


def _hyperparams(algo: str, env_id: str, path: str | Path | None) -> dict[str, Any]:
    from importlib.resources import files

    from tightpack.train import load_hyperparams

    p = Path(path) if path is not None else Path(str(files("tightpack") / "hyperparams" / f"{algo}.yaml"))
    return load_hyperparams(p, env_id)


def _quick_hyperparams(algo: str, hp: dict[str, Any], n_envs: int) -> dict[str, Any]:
    """The shipped hyperparameters scaled to a run of a few hundred steps."""
    hp = dict(hp)
    hp["n_envs"] = n_envs
    model = dict(hp.get("model", {}))
    if algo == "ppo":
        model.update(n_steps=16, batch_size=32, n_epochs=1)
    else:
        model.update(buffer_size=1000, learning_starts=16, batch_size=32)
    hp["model"] = model
    hp["policy_kwargs"] = {"net_arch": [32, 32]}
    return hp


def _wall_budget(seconds: float) -> Any:
    """An SB3 callback that stops training after ``seconds`` of wall time."""
    from stable_baselines3.common.callbacks import BaseCallback

    deadline = time.monotonic() + seconds

    class WallBudget(BaseCallback):
        def _on_step(self) -> bool:
            return time.monotonic() < deadline

    return WallBudget()


def _curve(run_dir: Path) -> dict[str, list[float]] | None:
    """The evaluation callback's learning curve: timesteps, mean return and
    its 95 % interval per evaluation."""
    import numpy as np

    from tightpack.evaluation import interval95

    f = run_dir / "eval" / "evaluations.npz"
    if not f.exists():
        return None
    d = np.load(f)
    ts = [int(t) for t in d["timesteps"]]
    res = d["results"]
    means = [float(np.mean(r)) for r in res]
    ci = [interval95([float(x) for x in r]) for r in res]
    return {"timesteps": ts, "mean_return": means, "ci_low": [c[0] for c in ci], "ci_high": [c[1] for c in ci]}


def verdict(learned: dict[str, Any], scripted: dict[str, Any]) -> str:
    """Whether a learned policy's report beats the scripted one's (see the
    module docs): ``beats``, ``clearly beats`` or ``does not beat``, with the
    numbers."""

    def get(r: dict[str, Any], k: str) -> tuple[float, list[float]]:
        v = r.get(k)
        ci = r.get("intervals", {}).get(k, [math.nan, math.nan])
        return (math.nan if v is None else float(v)), ci

    (ve, vci), (se, sci) = get(learned, "volumetric_error_pct"), get(scripted, "volumetric_error_pct")
    (vr, rci), (sr, srci) = get(learned, "recall_5mm"), get(scripted, "recall_5mm")
    (vp, _), (sp, _) = get(learned, "push_mm_per_placement"), get(scripted, "push_mm_per_placement")
    nums = f"vol. error {ve:.2f} % vs {se:.2f} %, recall@5mm {vr:.3f} vs {sr:.3f}"
    if not (math.isnan(vp) or math.isnan(sp)):
        nums += f", push {vp:.1f} vs {sp:.1f} mm/placement"
    # no more pushing than the scripted action (where both report it)
    pushes_more = not (math.isnan(vp) or math.isnan(sp)) and vp > sp
    if not (ve < se and vr > sr) or pushes_more:
        return f"does not beat the scripted action ({nums})"
    clear = vci[1] < sci[0] and rci[0] > srci[1]
    return f"{'clearly beats' if clear else 'beats (intervals overlap)'} the scripted action ({nums})"


def compare(
    *,
    out: str | Path,
    envs: tuple[str, ...] | list[str] = DEFAULT_ENVS,
    algos: tuple[str, ...] | list[str] = DEFAULT_ALGOS,
    noises: tuple[str, ...] | list[str] = ("low", "high"),
    train_noise: str = "high",
    episodes: int = 20,
    seed: int = 0,
    timesteps: int | None = None,
    budget_min: float | None = None,
    quick: bool = False,
    load: str | Path | None = None,
    hyperparams: dict[str, str | Path] | None = None,
    workers: int = 2,
    device: str = "cpu",
    progress: bool = True,
    say: Callable[[str], None] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Train (or load), evaluate and report (see the module docs). Returns
    the document written to ``compare.json``."""
    from tightpack.errors import ConfigError
    from tightpack.evaluation import evaluate
    from tightpack.train import train

    say = say or (lambda m: print(m, file=sys.stderr))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if quick:
        episodes = min(episodes, QUICK["episodes"])
        noises = QUICK["noises"]
        timesteps = QUICK["timesteps"] if timesteps is None else timesteps
    for a in algos:
        if a not in ("ppo", "sac"):
            raise ConfigError(f"algo {a!r}: allowed ['ppo', 'sac']")
    if episodes < 1:
        raise ConfigError(f"episodes = {episodes}: must be >= 1")
    runs_dir = Path(load) if load is not None else out / "runs"
    per_run_s = None if budget_min is None else 60.0 * budget_min / max(len(envs) * len(algos), 1)
    t0 = time.monotonic()
    trained: dict[str, dict[str, Any]] = {}
    for env_id in envs:
        for algo in algos:
            hp = _hyperparams(algo, env_id, (hyperparams or {}).get(algo))
            env_kwargs = dict(hp.get("env_kwargs", {}))
            if quick:
                hp = _quick_hyperparams(algo, hp, QUICK["n_envs"])
                env_kwargs.update(QUICK["env_kwargs"])
            env_kwargs["noise"] = train_noise
            hp["env_kwargs"] = env_kwargs
            run_dir = runs_dir / f"{env_id.replace('/', '_')}_{algo}_seed{seed}"
            model = run_dir / "final_model.zip"
            t = time.monotonic()
            if load is None:
                steps = timesteps if timesteps is not None else int(hp.get("total_timesteps", 100_000))
                say(f"train {algo} on {env_id}: up to {steps} steps (noise {train_noise})")
                cbs = [_wall_budget(per_run_s)] if per_run_s is not None else None
                model = train(
                    env_id,
                    algo,
                    hp,
                    total_timesteps=steps,
                    seed=seed,
                    log_dir=runs_dir,
                    eval_freq=max(steps // 8, int(hp.get("n_envs", 1))),
                    eval_episodes=2 if quick else 5,
                    checkpoint_freq=max(steps, 1),
                    progress_bar=progress,
                    device=device,
                    extra_callbacks=cbs,
                )
            elif not model.exists():
                # a run cut off before its final save still has the
                # evaluation callback's best checkpoint: use it and say so
                best = run_dir / "best" / "best_model.zip"
                if not best.exists():
                    raise ConfigError(f"--load {load}: no {model} (nor {best})")
                say(f"{run_dir.name}: no final_model.zip (the run was cut off); using {best}")
                model = best
            cfg = json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").exists() else {}
            trained[f"{env_id}|{algo}"] = {
                "env_id": env_id,
                "algo": algo,
                "model": str(model),
                "train_wall_s": None if load is not None else time.monotonic() - t,
                "checkpoint": "final" if model.name == "final_model.zip" else "best (run cut off before its final save)",
                "config": cfg,
                "curve": _curve(run_dir),
                "env_kwargs": env_kwargs,
            }
    reports: list[dict[str, Any]] = []
    verdicts: list[dict[str, Any]] = []
    for env_id in envs:
        runs = [r for r in trained.values() if r["env_id"] == env_id]
        eval_kwargs = {k: v for k, v in runs[0]["env_kwargs"].items() if k != "noise"} if runs else {}
        for noise in noises:
            rows: dict[str, dict[str, Any]] = {}
            for name, policy in [("scripted-v1", "scripted-v1"), ("random", "random")] + [
                (r["algo"], r["model"]) for r in runs
            ]:
                say(f"evaluate {name} on {env_id}, noise {noise}: {episodes} held-out episodes")
                rep = evaluate(
                    policy,
                    env_id=env_id,
                    noise=noise,
                    episodes=episodes,
                    seed=HELDOUT_SEED,
                    workers=workers,
                    env_kwargs=eval_kwargs,
                    progress=progress,
                )
                rep["policy"] = name
                rows[name] = rep
                reports.append(rep)
            for r in runs:
                verdicts.append(
                    {
                        "env_id": env_id,
                        "noise": noise,
                        "algo": r["algo"],
                        "verdict": verdict(rows[r["algo"]], rows["scripted-v1"]),
                    }
                )
    doc = {
        "command": command,
        "quick": quick,
        "config": {
            "envs": list(envs),
            "algos": list(algos),
            "noises": list(noises),
            "train_noise": train_noise,
            "episodes": episodes,
            "seed": seed,
            "heldout_seed": HELDOUT_SEED,
            "timesteps": timesteps,
            "budget_min": budget_min,
            "load": None if load is None else str(load),
        },
        "wall_s": time.monotonic() - t0,
        "trained": list(trained.values()),
        "reports": reports,
        "verdicts": verdicts,
    }
    write_report(doc, out)
    return doc


def write_report(doc: dict[str, Any], out: str | Path) -> None:
    """Write ``compare.json``, ``compare.md`` and the two PNGs of ``doc``."""
    from tightpack.evaluation import markdown_table

    out = Path(out)
    (out / "compare.json").write_text(json.dumps(doc, indent=2, default=str))
    cfg = doc["config"]
    lines = [
        "# Learned against scripted (`tightpack compare`)",
        "",
        f"Command: `{doc.get('command') or 'tightpack compare'}`"
        + (" (**--quick: a smoke run, not a result**)" if doc.get("quick") else ""),
        "",
        *([doc["note"], ""] if doc.get("note") else []),
        f"Trained at noise {cfg['train_noise']}, seed {cfg['seed']}; evaluated on {cfg['episodes']} held-out piles"
        f" per row (seeds {cfg['heldout_seed']}..{cfg['heldout_seed'] + cfg['episodes'] - 1}), mean [95 % interval]."
        f" Wall time {doc['wall_s'] / 60:.1f} min.",
        "",
        "## Training runs",
        "",
        "| env | algo | timesteps (last evaluation) | train wall time | checkpoint | model |",
        "|---|---|---|---|---|---|",
    ]
    for r in doc["trained"]:
        ts = r["curve"]["timesteps"][-1] if r.get("curve") and r["curve"]["timesteps"] else "-"
        wall = "loaded" if r.get("train_wall_s") is None else f"{r['train_wall_s'] / 60:.1f} min"
        lines.append(
            f"| {r['env_id'].split('/')[-1]} | {r['algo']} | {ts} | {wall} | {r.get('checkpoint', 'final')} | `{r['model']}` |"
        )
    for env_id in cfg["envs"]:
        for noise in cfg["noises"]:
            reps = [r for r in doc["reports"] if r.get("env_id") == env_id and r.get("noise") == noise]
            if not reps:
                continue
            lines += ["", f"## {env_id.split('/')[-1]}, noise {noise}", "", markdown_table(reps).rstrip()]
            rets = ", ".join(f"{r['policy']} {r.get('mean_return', float('nan')):.2f}" for r in reps)
            lines += ["", f"Mean return: {rets}."]
    lines += ["", "## Verdicts", ""]
    lines += [f"- {v['env_id'].split('/')[-1]}, {v['algo']}, noise {v['noise']}: {v['verdict']}" for v in doc["verdicts"]]
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    _plot(doc, out)


def _plot(doc: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = doc["config"]
    envs = cfg["envs"]
    fig, axes = plt.subplots(1, len(envs), figsize=(5.5 * len(envs), 4), squeeze=False)
    for ax, env_id in zip(axes[0], envs):
        for r in (r for r in doc["trained"] if r["env_id"] == env_id):
            c = r.get("curve")
            if not c or not c["timesteps"]:
                continue
            ax.plot(c["timesteps"], c["mean_return"], marker="o", label=r["algo"])
            ax.fill_between(c["timesteps"], c["ci_low"], c["ci_high"], alpha=0.2)
        for name, style in (("scripted-v1", "--"), ("random", ":")):
            reps = [
                x
                for x in doc["reports"]
                if x.get("env_id") == env_id and x["policy"] == name and x.get("noise") == cfg["train_noise"]
            ] or [x for x in doc["reports"] if x.get("env_id") == env_id and x["policy"] == name]
            if reps and reps[0].get("mean_return") is not None:
                ax.axhline(reps[0]["mean_return"], linestyle=style, color="k", label=f"{name} (held-out)")
        ax.set_title(env_id.split("/")[-1])
        ax.set_xlabel("timesteps")
        ax.set_ylabel("episode return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=120)
    plt.close(fig)

    groups = [(e, n) for e in envs for n in cfg["noises"]]
    fig, axes = plt.subplots(
        len(groups), len(PLOT_KEYS), figsize=(3.2 * len(PLOT_KEYS), 2.6 * len(groups)), squeeze=False
    )
    for gi, (env_id, noise) in enumerate(groups):
        reps = [r for r in doc["reports"] if r.get("env_id") == env_id and r.get("noise") == noise]
        names = [r["policy"] for r in reps]
        for ki, (k, label) in enumerate(PLOT_KEYS):
            ax = axes[gi][ki]
            vals = [r.get(k) if r.get(k) is not None else math.nan for r in reps]
            ci = [r.get("intervals", {}).get(k, [v, v]) for r, v in zip(reps, vals)]
            err = [[max(v - c[0], 0.0) for v, c in zip(vals, ci)], [max(c[1] - v, 0.0) for v, c in zip(vals, ci)]]
            ax.bar(range(len(reps)), vals, yerr=err, capsize=3, color=[f"C{i}" for i in range(len(reps))])
            ax.set_xticks(range(len(reps)))
            ax.set_xticklabels(names, fontsize=7, rotation=20)
            ax.set_title(f"{env_id.split('/')[-1]} {noise}: {label}", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "metrics.png", dpi=120)
    plt.close(fig)
