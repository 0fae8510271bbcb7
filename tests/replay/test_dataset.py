"""A dataset's tuples turned into a recording after the fact."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import pipeline
from pipeline.agents.simple import RandomAgent
from pipeline.core.loop import run_trial
from pipeline.store import open_dataset
from pipeline.store.schema import TupleArrays
from replay.dataset import episodes_from_tuples, tuples_to_recording
from replay.viewer import read_summary
from tests.conftest import timbrel

from .conftest import TupleRecorder, columns


def tiny_dataset(episodes: int = 2) -> TupleArrays:
    task = pipeline.tasks.get_spec("mc2d-standard")
    recorder = TupleRecorder()
    env = pipeline.tasks.make("mc2d-standard", seed=3)
    for _ in run_trial(env, RandomAgent(task, 3), episodes, 3, [recorder]):
        pass
    return recorder.tuples()


def shuffled(t: TupleArrays, seed: int = 0) -> TupleArrays:
    order = np.random.default_rng(seed).permutation(len(t.episode))
    return TupleArrays(**{f.name: getattr(t, f.name)[order] for f in dataclasses.fields(t)})


def test_episodes_come_back_in_order_from_shuffled_rows() -> None:
    tuples = tiny_dataset()
    episodes = list(episodes_from_tuples(shuffled(tuples)))
    assert [e.episode for e in episodes] == [0, 1]
    assert [e.first_step for e in episodes] == [0, 500]
    np.testing.assert_array_equal(episodes[1].states, tuples.state[500:])
    np.testing.assert_array_equal(episodes[1].final_state, tuples.next_state[-1])
    assert [e.ret for e in episodes] == [-500.0, -500.0]


def test_tiny_dataset_becomes_a_recording(rrd: Callable[[str], Path]) -> None:
    path = rrd("dataset.rrd")
    tuples = shuffled(tiny_dataset())
    episodes, steps = tuples_to_recording(pipeline.tasks.get_spec("mc2d-standard"), tuples, path)
    assert (episodes, steps) == (2, 1000)
    summary = read_summary(path)
    assert (summary.episodes, summary.steps) == (2, 1000)
    assert summary.rows["/mountain/car"] == 1000
    assert summary.rows["/episode/return"] == 2


def test_tuples_that_do_not_fit_the_task_are_clear_errors(tmp_path: Path) -> None:
    tuples = tiny_dataset(1)
    task3d = pipeline.tasks.get_spec("mc3d")
    with pytest.raises(ValueError, match=r"column 'state' has shape \(500, 2\), expected \(500, 4\)"):
        tuples_to_recording(task3d, tuples, tmp_path / "x.rrd")
    bad = dataclasses.replace(tuples, action=tuples.action + 5)
    with pytest.raises(ValueError, match=r"column 'action' holds values outside 0\.\.2"):
        tuples_to_recording(pipeline.tasks.get_spec("mc2d-standard"), bad, tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()


def test_a_recorded_dataset_becomes_a_recording_from_the_command_line(
    tmp_path: Path, rrd: Callable[[str], Path]
) -> None:
    from pipeline.commands.record import RecordConfig, record

    manifest = record(
        RecordConfig(out=tmp_path / "ds", task="mc3d", agent="bang-bang", episodes=2, progress=False)
    )
    path = rrd("ds.rrd")
    out = timbrel("replay", tmp_path / "ds", "--out", path)
    assert out.returncode == 0, out.stderr
    assert f"2 episodes, {manifest.transitions} steps" in out.stdout
    summary = read_summary(path)
    assert (summary.episodes, summary.steps) == (2, manifest.transitions)
    assert summary.rows["/mountain/car"] == manifest.transitions
    car = columns(path, "mountain/car")["Points3D:positions"]
    tuples = open_dataset(tmp_path / "ds").arrays()
    np.testing.assert_allclose([p[0][0] for p in car], tuples.state[:, 0], atol=1e-6)
