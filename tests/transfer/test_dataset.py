"""`from_dataset` / `index_dataset` against the store's API (`open_dataset(path).manifest.task`, `.arrays()`).

The store lives on another branch; until it is merged these tests stand it in
with an object of the documented shape, so they check our side only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import pipeline.store
from pipeline.store.schema import TupleArrays
from pipeline.tasks import TaskSpec, get_spec
from pipeline.transfer import SourceIndex, from_dataset, index_dataset
from pipeline.transfer.mapping import builtin_path

MC2D, MC3D = get_spec("mc2d-standard"), get_spec("mc3d")


@dataclass(frozen=True)
class Manifest:
    task: TaskSpec


@dataclass(frozen=True)
class Dataset:
    manifest: Manifest
    tuples: TupleArrays

    def arrays(self, action: int | None = None, episodes: object = None) -> TupleArrays:
        return self.tuples


def stand_in(monkeypatch: pytest.MonkeyPatch, task: TaskSpec, n: int) -> TupleArrays:
    rng = np.random.default_rng(0)
    state = rng.uniform(task.low, task.high, (n, task.n_dims))
    arrays = TupleArrays(
        np.zeros(n, np.int64),
        np.arange(n),
        state,
        rng.integers(0, task.n_actions, n),
        -np.ones(n),
        state + 0.001,
        np.zeros(n, bool),
        np.zeros(n, bool),
    )
    monkeypatch.setattr(
        pipeline.store, "open_dataset", lambda path: Dataset(Manifest(task), arrays), raising=False
    )
    return arrays


def test_from_dataset_holds_the_stores_arrays(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    arrays = stand_in(monkeypatch, MC2D, 50)
    instances = from_dataset(tmp_path)
    assert instances.task == MC2D
    assert instances.state is arrays.state and instances.next_state is arrays.next_state
    assert str(tmp_path) in instances.origin
    index = index_dataset(tmp_path, MC3D)
    assert isinstance(index, SourceIndex) and index.stats.trees_built == 0
    assert index.neighbours(np.zeros((1, 4)), 0, 5).valid.all()


def test_mapping_for_another_source_than_the_dataset(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    stand_in(monkeypatch, get_spec("mc2d-highpower"), 50)
    builtin = builtin_path(MC2D, MC3D)
    with pytest.raises(ValueError, match=r"source_task = 'mc2d-standard', but the source dataset is task"):
        index_dataset(tmp_path, MC3D, builtin)


def test_mapping_for_another_target(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    stand_in(monkeypatch, MC2D, 50)
    with pytest.raises(
        ValueError, match=r"no built-in mapping from task 'mc2d-standard' to task 'mc2d-nogoal'"
    ):
        index_dataset(tmp_path, get_spec("mc2d-nogoal"))


def test_empty_dataset(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    stand_in(monkeypatch, MC2D, 0)
    with pytest.raises(ValueError, match=rf"dataset {tmp_path} holds no instances"):
        index_dataset(tmp_path, MC3D)
