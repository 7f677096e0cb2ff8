"""``tightpack compare`` (needs the [train] extra): a quick run trains, evaluates
on held-out seeds against the scripted action and random, and writes the
JSON, the Markdown table, the learning curves and the metric bars; the
verdict follows the rule it states."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from tightpack import compare as C  # noqa: E402

pytestmark = pytest.mark.train


def test_quick_compare_writes_the_report(tmp_path, capsys):
    from tightpack.cli import main

    argv = ["compare", "--quick", "--quiet", "--out", str(tmp_path), "--env", "PackPlace-v0"]
    assert main([*argv, "--algo", "ppo", "--algo", "sac", "--timesteps", "24"]) == 0
    out = capsys.readouterr().out
    assert "tightpack/PackPlace-v0 sac noise low:" in out and "scripted action" in out
    for f in ("compare.json", "compare.md", "learning_curves.png", "metrics.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    back = json.loads((tmp_path / "compare.json").read_text())
    assert back["config"]["heldout_seed"] == C.HELDOUT_SEED
    names = [r["policy"] for r in back["reports"]]
    assert names == ["scripted-v1", "random", "ppo", "sac"]
    for r in back["reports"]:
        assert r["episodes"] == 2 and r["noise"] == "low"
        # held-out piles: the same seeds for every policy, none a training seed
        assert [e["seed"] for e in r["per_episode"]] == [C.HELDOUT_SEED, C.HELDOUT_SEED + 1]
        assert 0.0 <= r["slots_filled_rate"] <= 1.0
    # the scripted action (V2's own plan) fills more than random actions
    rep = {r["policy"]: r for r in back["reports"]}
    assert rep["scripted-v1"]["slots_filled_rate"] > rep["random"]["slots_filled_rate"]
    assert [t["algo"] for t in back["trained"]] == ["ppo", "sac"]
    for run in back["trained"]:
        assert run["model"].endswith("final_model.zip") and (tmp_path / "runs").exists()
        assert run["config"]["seed"] == 0 and run["config"]["hyperparams"]["env_kwargs"]["noise"] == "high"
    assert len(back["verdicts"]) == 2 and all("scripted action" in v["verdict"] for v in back["verdicts"])
    md = (tmp_path / "compare.md").read_text()
    assert "--quick" in md and "| ppo | PackPlace-v0 | low | 2 |" in md
    # reloading the runs evaluates them without training again
    again = C.compare(
        out=tmp_path / "again",
        envs=["tightpack/PackPlace-v0"],
        algos=["ppo"],
        quick=True,
        load=tmp_path / "runs",
        progress=False,
        say=lambda m: None,
    )
    assert [r["policy"] for r in again["reports"]] == ["scripted-v1", "random", "ppo"]
    # the same deterministic policy on the same held-out piles: the same episodes
    strip = lambda eps: [{k: v for k, v in e.items() if k != "wall_time_s"} for e in eps]  # noqa: E731
    assert strip(again["reports"][2]["per_episode"]) == strip(rep["ppo"]["per_episode"])


def _rep(ve, vci, r5, rci):
    return {"volumetric_error_pct": ve, "recall_5mm": r5, "intervals": {"volumetric_error_pct": vci, "recall_5mm": rci}}


def test_the_verdict_rule():
    scripted = _rep(5.0, [4.0, 6.0], 0.40, [0.30, 0.50])
    assert C.verdict(_rep(2.0, [1.5, 2.5], 0.80, [0.70, 0.90]), scripted).startswith("clearly beats")
    assert C.verdict(_rep(4.5, [3.0, 6.0], 0.45, [0.30, 0.60]), scripted).startswith("beats (intervals overlap)")
    # better on one metric only: no
    assert C.verdict(_rep(2.0, [1.5, 2.5], 0.30, [0.2, 0.4]), scripted).startswith("does not beat")
    assert C.verdict(_rep(6.0, [5.0, 7.0], 0.90, [0.8, 1.0]), scripted).startswith("does not beat")
    # better on both, but pushing more per placement than the scripted action: no
    pushy = {**_rep(2.0, [1.5, 2.5], 0.80, [0.70, 0.90]), "push_mm_per_placement": 40.0}
    calm = {**scripted, "push_mm_per_placement": 25.0}
    assert C.verdict(pushy, calm).startswith("does not beat")
    assert "push 40.0 vs 25.0 mm/placement" in C.verdict(pushy, calm)
    assert C.verdict({**pushy, "push_mm_per_placement": 20.0}, calm).startswith("clearly beats")

