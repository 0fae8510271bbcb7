"""The trial runner: tables, done markers, resuming, transfer hooks, the local and Ray backends."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.experiments.backends import BackendConfig
from pipeline.experiments.experiment import ExperimentConfig, plan, run_experiment
from pipeline.experiments.paper import SMOKE, Experiment
from pipeline.experiments.trials import Condition, SourceRecipe, TrialJob, run_trial_job

TINY = dataclasses.replace(
    SMOKE,
    name="tiny",
    conditions=tuple(dataclasses.replace(c, episodes=3) for c in SMOKE.conditions),
    trials=2,
)


def _cfg(tmp_path: Path, **backend: object) -> ExperimentConfig:
    return ExperimentConfig(name="tiny", out=tmp_path, backend=BackendConfig(**backend))  # type: ignore[arg-type]


def _starts(folder: Path) -> dict[str, int]:
    paths = sorted(folder.rglob("*.starts"))
    return {str(p.relative_to(folder)): len(p.read_text().splitlines()) for p in paths}


def test_inline_run_writes_tables_markers_and_outputs(tmp_path: Path) -> None:
    report = run_experiment(TINY, _cfg(tmp_path, workers=1))
    folder = tmp_path / "tiny"
    table = pq.read_table(folder / "sarsa" / "trial-01.parquet")
    assert table.column_names[:5] == ["episode", "steps", "return", "goal", "seconds"]
    assert "epsilon" in table.column_names  # the agent's end_episode stats
    assert table.column("episode").to_pylist() == [0, 1, 2]
    assert table.column("epsilon").to_pylist()[1] == pytest.approx(0.0999)
    marker = json.loads((folder / "bang-bang" / "trial-00.json").read_text())
    assert marker["seed"] == 0 and marker["episodes"] == 3 and marker["final_goal"] is True
    assert json.loads((folder / "bang-bang" / "trial-01.json").read_text())["seed"] == 1
    for name in ("curves.png", "ttests.csv", "success.csv", "wall_time.csv", "report.md"):
        assert (folder / name).stat().st_size > 0
    text = report.read_text()
    assert "| Bang-bang | bang-bang | mc2d-standard | none | 2 | 3 |" in text
    assert "bang-bang beats random at every point | 1 | 1/1 points" in text
    assert not list(folder.rglob("*.partial.parquet"))


def test_rerun_skips_finished_trials_and_redoes_unfinished(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    folder = tmp_path / "tiny"
    (folder / "sarsa" / "trial-01.json").unlink()  # as if killed before it finished
    mtime = (folder / "random" / "trial-00.parquet").stat().st_mtime_ns
    _, todo, done = plan(TINY, _cfg(tmp_path))
    assert [j.key for j in todo] == ["sarsa/trial-01"] and len(done) == 5
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    starts = _starts(folder)
    assert starts.pop("sarsa/trial-01.starts") == 2
    assert set(starts.values()) == {1}  # nothing else ran again
    assert (folder / "random" / "trial-00.parquet").stat().st_mtime_ns == mtime


def test_finished_trials_of_another_run_are_refused(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    longer = dataclasses.replace(_cfg(tmp_path, workers=1), episodes=4)
    with pytest.raises(ValueError, match="written by a different run"):
        run_experiment(TINY, longer)


def test_partial_table_is_flushed_while_running(tmp_path: Path) -> None:
    cond = Condition(label="Sarsa", task="mc2d-standard", agent="sarsa", episodes=2)
    job = TrialJob(cond, 0, 0, tmp_path, tmp_path / "sources", flush_seconds=0.0)
    reports: list[int] = []
    outcome = run_trial_job(job, reports.append)
    assert sum(reports) == 2
    partial = pq.read_table(job.path(".partial.parquet"))
    assert partial.column("episode").to_pylist() == [0, 1] == outcome.columns["episode"]


def test_transfer_condition_fails_clearly_until_the_hooks_exist(tmp_path: Path) -> None:
    cond = Condition(
        label="TIMBREL", task="mc3d", agent="sarsa", episodes=2, source=SourceRecipe("mc2d-standard", "sarsa")
    )
    exp = Experiment(name="transfer", title="t", conditions=(cond,), baseline="TIMBREL", trials=1)
    with pytest.raises(ValueError, match=r"needs TIMBREL \(pipeline.transfer\).*not available"):
        run_experiment(exp, _cfg(tmp_path, workers=1))
    assert not (tmp_path / "transfer" / "timbrel").exists()


def test_process_pool_backend(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=2))
    assert len(list((tmp_path / "tiny").rglob("trial-*.json"))) == 6
    assert set(_starts(tmp_path / "tiny").values()) == {1}


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (extra 'ray')")
def test_ray_backend_on_a_local_ray(tmp_path: Path) -> None:
    small = dataclasses.replace(TINY, trials=1)
    report = run_experiment(small, _cfg(tmp_path, backend="ray", workers=1))
    assert len(list((tmp_path / "tiny").rglob("trial-*.json"))) == 3
    assert "| Sarsa | sarsa | mc2d-standard | none | 1 | 3 |" in report.read_text()
