"""The one runner: `learn` and `experiment` write the same table, resume the same way, refuse alike."""

from __future__ import annotations

import math
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import tasks
from pipeline.agents import AGENTS
from pipeline.commands.learn import LearnConfig, main
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource
from pipeline.core.loop import EpisodeResult
from pipeline.experiments import runner
from pipeline.experiments.checkpoint import FORMAT, Checkpoint, load_checkpoint, save_checkpoint
from pipeline.experiments.table import append, empty_columns, read_table, results, write_table
from pipeline.experiments.trials import Condition, TrialJob, TrialOutcome, done_marker, finish, run_trial_job
from pipeline.tasks.spec import TaskSpec


class Patchy:
    """Random actions; reports `even` in even episodes, `odd` in odd ones, `steps` (a base name) in all."""

    name = "patchy"

    def __init__(self, task: TaskSpec, seed: int) -> None:
        self.n, self.rng, self.episodes = task.n_actions, np.random.default_rng(seed), 0

    def act(self, state: np.ndarray) -> int:
        return int(self.rng.integers(self.n))

    def observe(self, transition: Transition) -> None:
        pass

    def end_episode(self) -> dict[str, float]:
        self.episodes += 1
        stat = {"even": 1.0} if self.episodes % 2 else {"odd": 2.0}
        return {**stat, "steps": -1.0}

    def params(self) -> dict[str, Any]:
        return {}


def _patchy(
    task: TaskSpec, seed: int, options: Mapping[str, Any] | None = None, source: InstanceSource | None = None
) -> Patchy:
    return Patchy(task, seed)


@pytest.fixture
def patchy(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setitem(AGENTS, "patchy", _patchy)
    return "patchy"


def _nan_columns(columns: Mapping[str, list[Any]]) -> dict[str, list[float | None]]:
    return {
        name: [None if math.isnan(v) else v for v in columns[name]] for name in ("even", "odd", "agent_steps")
    }


EXPECTED = {"even": [1.0, None, 1.0], "odd": [None, 2.0, None], "agent_steps": [-1.0, -1.0, -1.0]}


def test_a_statistic_an_episode_does_not_report_is_nan_in_learn_and_in_experiment_tables(
    tmp_path: Path, patchy: str
) -> None:
    main(LearnConfig(task="mc2d-standard", agent=patchy, episodes=3, out=tmp_path / "learn", progress=False))
    learned = pq.read_table(tmp_path / "learn" / "episodes.parquet")
    cond = Condition(label="Patchy", task="mc2d-standard", agent=patchy, episodes=3)
    job = TrialJob(cond, 0, 0, tmp_path / "exp" / cond.slug, tmp_path / "sources")
    finish(job, run_trial_job(job))
    trial = pq.read_table(job.path(".parquet"))
    assert learned.schema.remove_metadata() == trial.schema.remove_metadata()  # one writer, one schema
    assert learned.column_names == [
        "episode",
        "steps",
        "return",
        "success",
        "seconds",
        "even",
        "agent_steps",
        "odd",
    ]
    assert _nan_columns(learned.to_pydict()) == EXPECTED == _nan_columns(trial.to_pydict())
    same = ["episode", "steps", "return", "success"]
    assert learned.select(same).equals(trial.select(same))  # the same seed: the same run


def test_a_table_reads_back_the_statistics_each_episode_reported(tmp_path: Path) -> None:
    columns = empty_columns()
    for i, stats in enumerate(({"a": 1.0}, {"b": 2.0}, {})):
        append(columns, EpisodeResult(i, 10 + i, -10.0 - i, i == 2, 0.5, stats))
    write_table(columns, tmp_path / "t.parquet")
    back = results(read_table(tmp_path / "t.parquet"))
    assert [r.stats for r in back] == [{"a": 1.0}, {"b": 2.0}, {}]
    assert [(r.episode, r.steps, r.ret, r.success) for r in back] == [
        (0, 10, -10.0, False), (1, 11, -11.0, False), (2, 12, -12.0, True),
    ]  # fmt: skip
    old = pq.read_table(tmp_path / "t.parquet").rename_columns(
        ["episode", "steps", "return", "goal", "seconds", "a", "b"]
    )
    pq.write_table(old, tmp_path / "old.parquet")  # a table from before the task layer: `goal`
    assert read_table(tmp_path / "old.parquet")["success"] == [False, False, True]
    pq.write_table(pq.read_table(tmp_path / "t.parquet").drop(["success"]), tmp_path / "x.parquet")
    with pytest.raises(ValueError, match=r"x.parquet: not a timbrel episode table \(no column success\)"):
        read_table(tmp_path / "x.parquet")


def test_learn_and_experiment_say_the_same_when_a_folder_holds_another_run(tmp_path: Path) -> None:
    out = tmp_path / "learn"
    main(LearnConfig(task="mc2d-standard", agent="random", episodes=1, seed=0, out=out, progress=False))
    with pytest.raises(ValueError) as learn:
        main(LearnConfig(task="mc2d-standard", agent="random", episodes=1, seed=1, out=out, resume=True))
    cond = Condition(label="Random", task="mc2d-standard", agent="random", episodes=1)
    job = TrialJob(cond, 0, 0, tmp_path / "exp" / cond.slug, tmp_path / "sources")
    finish(job, TrialOutcome(run_trial_job(job).columns, 1.0, {}))
    other = TrialJob(cond, 0, 1, job.folder, job.sources)
    with pytest.raises(ValueError) as experiment:
        done_marker(other)
    said = "holds another run (seed 0, not 1): "
    assert str(learn.value).startswith(f"{out} {said}")
    assert str(experiment.value).startswith(f"{job.path('.json')} {said}")


class _Killed(Exception):
    pass


def test_a_run_stopped_after_a_checkpoint_resumes_to_the_uninterrupted_table(tmp_path: Path) -> None:
    def plan(folder: Path) -> runner.RunPlan:
        return runner.RunPlan({"what": "sarsa"}, 3, 6, folder / "t.parquet", folder / "t.ckpt.pkl",
                              checkpoint_seconds=1e-9)  # fmt: skip

    def fresh() -> tuple[Any, Any]:
        spec = tasks.get_spec("mc2d-highpower")
        return AGENTS["sarsa"](spec, 3), tasks.make(spec.id, seed=3)

    whole = plan(tmp_path / "whole")
    whole.table.parent.mkdir()
    reference = runner.run(whole, runner.start(whole, fresh)).columns
    stopped = plan(tmp_path / "stopped")
    stopped.table.parent.mkdir()

    def kill_at_3(n: int) -> None:
        if len(pq.read_table(stopped.table)) == 3:
            raise _Killed

    with pytest.raises(_Killed):
        runner.run(stopped, runner.start(stopped, fresh), report=kill_at_3)
    ckpt = runner.start(stopped, lambda: pytest.fail("the checkpoint was not used"))
    assert len(ckpt.columns["episode"]) == 3
    resumed = runner.run(stopped, ckpt).columns
    assert len(set(reference["steps"])) > 2  # the curve moves: equality below means something
    assert {k: v for k, v in resumed.items() if k != "seconds"} == {
        k: v for k, v in reference.items() if k != "seconds"
    }
    assert read_table(stopped.table)["steps"] == reference["steps"]


def test_a_checkpoint_of_the_format_before_the_one_runner_is_ignored_with_a_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "t.ckpt.pkl"
    old = Checkpoint({"x": 1}, 0, None, None, empty_columns(), 0.0)  # type: ignore[arg-type]
    del old.format  # as pickled before the field: the class default must not answer for it
    with path.open("wb") as f:
        pickle.dump(old, f)
    assert load_checkpoint(path, {"x": 1}, 0) is None
    assert (
        f"checkpoint format 1, written by another timbrel; this one reads {FORMAT}" in capsys.readouterr().err
    )
    assert save_checkpoint(path, Checkpoint({"x": 1}, 0, None, None, empty_columns(), 0.0)) is None  # type: ignore[arg-type]
    assert load_checkpoint(path, {"x": 1}, 0) is not None
