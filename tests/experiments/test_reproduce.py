"""`timbrel reproduce`: a committed trial run again from its done marker gives the same table."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import pipeline
from pipeline.commands.experiment import run_experiment
from pipeline.experiments.registry import EXPERIMENTS
from pipeline.experiments.reproduce import condition_from_fingerprint
from pipeline.experiments.settings import transfer_guard
from tests.conftest import timbrel
from tests.experiments.test_trials import TINY, _cfg

RESULTS = Path(pipeline.__file__).resolve().parents[1] / "datasets" / "results"


def test_every_registered_condition_is_rebuilt_from_its_fingerprint() -> None:
    for exp in EXPERIMENTS.values():
        for c in exp.conditions:
            rebuilt = condition_from_fingerprint(c.fingerprint())
            assert rebuilt.fingerprint() == c.fingerprint()
            if c.transfers:  # the guard a fingerprint leaves out ("none") is the one rebuilt
                assert transfer_guard(rebuilt.agent, rebuilt.options) == transfer_guard(c.agent, c.options)


def test_every_committed_trial_can_be_rebuilt() -> None:
    markers = sorted(RESULTS.glob("*/**/trial-*.json"))
    assert len(markers) > 100
    for path in markers:
        condition_from_fingerprint(json.loads(path.read_text())["condition"])  # raises if it cannot


def test_a_rerun_trial_is_identical_and_a_changed_table_is_caught(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    marker = tmp_path / "tiny" / "sarsa" / "trial-01.json"
    same = timbrel("reproduce", str(marker))
    assert same.returncode == 0 and same.stdout.endswith("3 episodes, 5 columns: identical\n")
    table = pq.read_table(marker.with_suffix(".parquet"))
    steps = table.column("steps").to_pylist()
    steps[1] += 1
    pq.write_table(table.set_column(1, "steps", pa.array(steps)), marker.with_suffix(".parquet"))
    changed = timbrel("reproduce", str(marker))
    assert changed.returncode == 1
    assert f"DIFFERS: column steps, episode 2: {steps[1] - 1} here, {steps[1]} committed" in changed.stdout


def test_a_transfer_trial_records_its_source_again_and_matches(tmp_path: Path) -> None:
    from pipeline.experiments.paper import Experiment
    from pipeline.experiments.trials import Condition, SourceRecipe

    coarse = {"grid_points": 3, "transfer_guard": "on"}
    source = SourceRecipe("mc2d-standard", "random", 2)
    c = Condition(label="T", task="mc3d", agent="fitted-rmax", episodes=2, options=coarse, source=source)
    exp = Experiment(name="tiny", title="t", conditions=(c,), baseline="T", trials=1)
    run_experiment(exp, _cfg(tmp_path, workers=1))
    done = timbrel("reproduce", str(tmp_path / "tiny" / "t" / "trial-00.json"))
    assert done.returncode == 0 and "identical" in done.stdout, done.stdout + done.stderr


@pytest.mark.parametrize("folder", ["sensitivity/threshold-1-b-0.2-no-transfer"])
def test_a_committed_trial_reproduces_its_first_episodes(folder: str) -> None:
    done = timbrel("reproduce", str(RESULTS / folder / "trial-00.json"), "--episodes", "4")
    assert done.returncode == 0 and "4 episodes" in done.stdout and "identical" in done.stdout, done.stdout


def test_not_a_marker_is_a_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "trial-00.json"
    bad.write_text("{}")
    done = timbrel("reproduce", str(bad))
    assert (
        done.returncode == 2 and "not a trial done marker" in done.stderr and "Traceback" not in done.stderr
    )
    (tmp_path / "x.json").write_text(json.dumps({"condition": {}, "seed": 0, "trial": 0}))
    missing = timbrel("reproduce", str(tmp_path / "x.json"))
    assert missing.returncode == 2 and "x.parquet: missing" in missing.stderr
