"""The scenario suite (``config/scenarios/``): every file is a valid
scenario of the default cell (or of the cell it names in a ``# cell: PATH``
line), and V1 packs each on fixed piles.

The full table (20 piles per scenario, low and high noise, with and without
the mask) is ``scripts/scenario_suite.py``'s, committed under
``bench/results/scenario-suite-*``; here two piles per scenario at low noise
against a floor well below issue 15's target (0.98), so that a scenario
the pipeline cannot do at all (a mixed pile built from ``object`` only
filled 0.00 once, with exit status 0; the two mixed piles now fill each
product's block) fails the suite.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tightpack import _core

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "config" / "scenarios"
FILES = sorted(SUITE.glob("*.toml"))
# V1 at low noise, mean slots filled over seeds 3000 and 3001 (the suite's
# first piles); the floor for each scenario
FLOOR = 0.75
# Lower floors, each with its reason (none now: the sorted pile's seed 3001,
# which V1's nudge retry loop after false double lifts left at 3 of 7 slots,
# packs 7 of 7 since the post-pick check's second look; NOTES, session 18).
FLOORS: dict[str, float] = {}


def test_the_suite_spans_the_products_and_variants_the_issue_names():
    names = {f.stem for f in FILES}
    assert {
        "soap-3x3",
        "toothpaste-long",
        "tea-flat",
        "cube",
        "soap-two-layers",
        "soap-no-clearance",
        "soap-narrow-face",
        "mixed-soap-tea",
        "mixed-three",
        "sorted-soap-toothpaste",
    } <= names


def cell_of(path: Path) -> str | None:
    """The cell TOML a scenario names in a ``# cell: PATH`` line."""
    for line in path.read_text().splitlines():
        if line.strip().startswith("# cell:"):
            return (ROOT / line.strip()[len("# cell:") :].strip()).read_text()
    return None


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_v1_packs_each_scenario_of_the_suite(path: Path):
    text, _ = _core.evaluate_scripted(
        "v1", "low", 2, seed=3000, threads=2, cell_toml=cell_of(path), scenario_toml=path.read_text()
    )
    rep = json.loads(text)
    eps = rep["per_episode"]
    assert len(eps) == 2
    for e in eps:
        m = e["metrics"]
        assert m["num_slots"] == m["num_objects"] > 0
    assert rep["slots_filled_rate"] >= FLOORS.get(path.stem, FLOOR), (path.stem, rep["slots_filled_rate"], rep["failures"])


def test_the_suite_script_reruns_one_mask_setting_and_reuses_the_other(tmp_path: Path):
    """``--masks no --reuse OLD``: the rows without the mask run, the masked
    ones come from OLD (with their runs/ files), and the mask gap is taken
    against the reused rows."""
    import subprocess
    import sys

    script = ROOT / "scripts" / "scenario_suite.py"
    old = tmp_path / "old"
    (old / "runs").mkdir(parents=True)
    fake = {
        "meta": {"episodes": 2, "seed": 3000},
        "rows": [
            {"scenario": "cube", "noise": n, "mask": True, "episodes": 2, "seed": 3000, "rc": 0, "wall_s": 1.0,
             "slots_filled_rate": 0.5, "slots_ci95": 0.0, "volumetric_error_pct": 1.0, "volumetric_ci95": 0.0,
             "transfer_success_rate": 1.0, "corrections_per_bin": 1.0, "all_slots_filled": 0, "terminal": {},
             "failures": {}, "wall_s_per_bin": 1.0}
            for n in ("low", "high")
        ],
    }
    (old / "suite.json").write_text(json.dumps(fake))
    (old / "runs" / "cube-low-mask.json").write_text("{}")
    out = tmp_path / "new"
    cmd = [sys.executable, str(script), "--out", str(out), "--quick", "--only", "cube", "--threads", "2"]
    p = subprocess.run(cmd + ["--masks", "no", "--reuse", str(old / "suite.json")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rows = json.loads((out / "suite.json").read_text())["rows"]
    assert [(r["noise"], r["mask"]) for r in rows] == [("low", True), ("low", False), ("high", True), ("high", False)]
    for r in rows:
        if r["mask"]:
            assert r["slots_filled_rate"] == 0.5 and r["reused_from"] == str(old / "suite.json")
        else:
            assert "reused_from" not in r and r["rc"] == 0
            assert r["gap_to_mask"] == pytest.approx(0.5 - r["slots_filled_rate"])
    assert (out / "runs" / "cube-low-mask.json").read_text() == "{}"
    assert "reused from" in (out / "README.md").read_text()
    # --masks without --reuse (and the reverse) is an error; so is a file of another seed
    for bad in (["--masks", "no"], ["--reuse", str(old / "suite.json")], ["--masks", "no", "--reuse", str(old / "suite.json"), "--seed", "7"]):
        q = subprocess.run(cmd + bad, capture_output=True, text=True)
        assert q.returncode == 2, (bad, q.stderr)
