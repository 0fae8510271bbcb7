"""The mapping stage over real recorded datasets (runs once the dataset store is merged)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.agents.base import make_agent
from pipeline.core.loop import run_trial
from pipeline.tasks import get_spec, make
from pipeline.transfer import SourceIndex, from_dataset, index_dataset
from pipeline.transfer.mapping import builtin_path

store = pytest.importorskip("pipeline.store")
if not hasattr(store, "DatasetWriter"):
    pytest.skip("the dataset store is not merged yet", allow_module_level=True)

MC3D = get_spec("mc3d")


def record(folder: Path, task_id: str, episodes: int, seed: int = 0) -> Path:
    spec = get_spec(task_id)
    agent = make_agent("random", spec, seed)
    with store.DatasetWriter(folder, store.RunInfo(spec, "random", agent.params(), seed)) as writer:
        hook = store.Recorder(writer)
        for _ in run_trial(make(task_id), agent, episodes, seed, [hook]):
            pass
    return folder


def test_index_over_a_recorded_dataset(tmp_path: Path) -> None:
    folder = record(tmp_path / "src", "mc2d-standard", episodes=2)
    instances = from_dataset(folder)
    assert instances.task == get_spec("mc2d-standard") and instances.n == 1000
    index = index_dataset(folder, MC3D)
    assert index.stats.trees_built == 0
    xs = np.array([[-0.5, 0.0, -0.4, 0.01], [-0.6, 0.01, -0.5, -0.01]])
    got = index.neighbours(xs, MC3D.action_index("west"), 20)
    same = SourceIndex(index.mapping, instances).neighbours(xs, MC3D.action_index("west"), 20)
    assert got.valid.all()
    np.testing.assert_array_equal(got.states, same.states)
    np.testing.assert_array_equal(got.next_states, same.next_states)
    left = instances.state[instances.action == get_spec("mc2d-standard").action_index("left")]
    for x, rows in zip(xs, got.states, strict=True):
        for row in rows:  # one half held at x, the other a recorded Left state
            mapped = row[2:] if np.array_equal(row[:2], x[:2]) else row[:2]
            assert np.any(np.all(left == mapped, axis=1))


def test_mapping_written_for_another_source(tmp_path: Path) -> None:
    folder = record(tmp_path / "src", "mc2d-highpower", episodes=1)
    mapping = builtin_path(get_spec("mc2d-standard"), MC3D)
    with pytest.raises(ValueError, match=r"source_task = 'mc2d-standard', but the source dataset is task"):
        index_dataset(folder, MC3D, mapping)


def test_dataset_of_the_target_task(tmp_path: Path) -> None:
    folder = record(tmp_path / "src", "mc3d", episodes=1)
    with pytest.raises(ValueError, match=r"no built-in mapping from task 'mc3d' to task 'mc3d'"):
        index_dataset(folder, MC3D)


def test_empty_dataset(tmp_path: Path) -> None:
    folder = record(tmp_path / "src", "mc2d-standard", episodes=0)
    with pytest.raises(ValueError, match=rf"dataset {folder} holds no instances"):
        index_dataset(folder, MC3D)
