"""The same tests for every format (parametrized over the registry keys), and the reading API."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.store import STORAGES, DatasetWriter, RunInfo, TupleArrays, open_dataset
from pipeline.store.formats import parquet as parquet_storage
from pipeline.store.schema import DatasetError
from pipeline.tasks import get_spec

from .conftest import valid_tuples

FORMATS = sorted(STORAGES)


def _tuples(n_episodes: int, length: int, n_dims: int, seed: int) -> TupleArrays:
    """Valid tuples of `mc2d-standard` (2 dimensions) or `mc3d` (4); every episode ends at the goal."""
    return valid_tuples(get_spec("mc2d-standard" if n_dims == 2 else "mc3d"), n_episodes, length, seed)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("task", ["mc2d-standard", "mc3d"])
def test_round_trip_gives_the_tuples_written(tmp_path: Path, fmt: str, task: str) -> None:
    spec = get_spec(task)
    t = _tuples(4, 37, spec.n_dims, seed=1)
    with DatasetWriter(tmp_path / "ds", RunInfo(spec, "random", {"seed": 3}, 3), formats=(fmt,)) as w:
        for e in range(4):
            w.write_episode(t.slice(37 * e, 37 * (e + 1)))
    ds = open_dataset(tmp_path / "ds")
    back = ds.arrays(format=fmt)
    assert back.equals(t)
    assert [v.dtype for v in back.columns().values()] == [v.dtype for v in t.columns().values()]
    assert ds.manifest.episodes == 4 and ds.manifest.transitions == 148 and ds.manifest.goals == 4
    assert ds.manifest.task == spec and ds.manifest.params == {"seed": 3} and ds.manifest.seed == 3
    assert list(ds.episodes.length) == [37] * 4 and list(ds.episodes.goal) == [True] * 4


@pytest.mark.parametrize("name", ["goal", "random2d", "random3d"])
def test_both_formats_give_identical_tuples(datasets: dict[str, Path], name: str) -> None:
    ds = open_dataset(datasets[name])
    assert ds.arrays(format="parquet").equals(ds.arrays(format="mcap"))


@pytest.mark.parametrize("fmt", FORMATS)
def test_filters_by_action_and_episodes(datasets: dict[str, Path], fmt: str) -> None:
    ds = open_dataset(datasets["goal"])
    full = ds.arrays(format=fmt)
    for episodes in ([1], [2, 0], [0, 1, 2], []):
        rows = np.concatenate([np.flatnonzero(full.episode == e) for e in episodes] + [np.zeros(0, int)])
        assert ds.arrays(episodes=episodes, format=fmt).equals(full.take(rows))
        for action in range(ds.manifest.task.n_actions):
            expected = full.take(rows[full.action[rows] == action])
            assert ds.arrays(action=action, episodes=episodes, format=fmt).equals(expected)
    with pytest.raises(DatasetError, match="no episode 7"):
        ds.arrays(episodes=[7], format=fmt)
    with pytest.raises(DatasetError, match="no action 9"):
        ds.arrays(action=9, format=fmt)


def test_episode_index_matches_the_tuples(datasets: dict[str, Path]) -> None:
    ds = open_dataset(datasets["goal"])
    t, index = ds.arrays(), ds.episodes
    assert index.goal.all()  # bang-bang on the high-power task reaches the goal every episode
    for e, first, length in zip(index.episode, index.first_row, index.length, strict=True):
        rows = np.flatnonzero(t.episode == e)
        assert rows[0] == first and len(rows) == length
        assert t.terminated[rows[-1]] and not t.terminated[rows[:-1]].any()


def test_parquet_reads_only_the_row_groups_it_needs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(parquet_storage, "ROW_GROUP_ROWS", 50)
    spec = get_spec("mc2d-standard")
    t = _tuples(6, 40, 2, seed=2)
    with DatasetWriter(tmp_path / "ds", RunInfo(spec, "random", {}, 0), formats=("parquet",)) as w:
        w.write_episodes(t)
    ds = open_dataset(tmp_path / "ds")
    import pyarrow.parquet as pq

    assert pq.ParquetFile(ds.file("parquet")).metadata.num_row_groups == 5
    assert ds.arrays(episodes=[3, 4]).equals(t.slice(120, 200))
    assert ds.arrays().equals(t)


def test_parquet_full_read_is_zero_copy(datasets: dict[str, Path]) -> None:
    t = open_dataset(datasets["random2d"]).arrays()
    for name in ("episode", "step", "state", "action", "reward", "next_state"):
        assert not getattr(t, name).flags.owndata, name  # a view of the Arrow buffer


@pytest.mark.parametrize("fmt", FORMATS)
def test_append_adds_episodes_in_every_format(tmp_path: Path, fmt: str) -> None:
    spec = get_spec("mc2d-standard")
    a, b = _tuples(2, 30, 2, seed=3), _tuples(3, 20, 2, seed=4)
    with DatasetWriter(tmp_path / "ds", RunInfo(spec, "random", {}, 0), formats=(fmt,)) as w:
        w.write_episodes(a)
    with DatasetWriter(tmp_path / "ds", RunInfo(spec, "random", {}, 1), formats=(fmt,), mode="append") as w:
        assert w.first_episode == 2
        w.write_episodes(b)
    ds = open_dataset(tmp_path / "ds")
    t = ds.arrays()
    assert ds.manifest.episodes == 5 and ds.manifest.seeds == (0, 1)
    assert list(ds.episodes.length) == [30, 30, 20, 20, 20]
    assert t.slice(0, 60).equals(a)
    assert np.array_equal(t.episode[60:], b.episode + 2) and np.array_equal(t.state[60:], b.state)


def test_writer_close_is_idempotent_and_marks_complete_last(tmp_path: Path) -> None:
    spec = get_spec("mc2d-standard")
    w = DatasetWriter(tmp_path / "ds", RunInfo(spec, "random", {}, 0))
    w.write_episodes(_tuples(1, 10, 2, seed=5))
    with pytest.raises(DatasetError, match="incomplete"):
        open_dataset(tmp_path / "ds")
    first = w.close()
    assert w.close() is first and first.complete
    assert open_dataset(tmp_path / "ds").manifest.transitions == 10
    with pytest.raises(DatasetError, match="closed"):
        w.write_episodes(_tuples(1, 10, 2, seed=6))


def test_writer_refuses_broken_episodes(tmp_path: Path) -> None:
    spec = get_spec("mc2d-standard")
    t = _tuples(1, 10, 2, seed=7)
    with DatasetWriter(tmp_path / "ds", RunInfo(spec, "random", {}, 0)) as w:
        state = t.state.copy()
        state[4, 1] = np.nan
        with pytest.raises(DatasetError, match=r"state is not finite .* row 4"):
            w.write_episode(TupleArrays(**{**t.columns(), "state": state}))
        chained = t.next_state.copy()
        chained[2, 0] += 1
        with pytest.raises(DatasetError, match="next_state differs"):
            w.write_episode(TupleArrays(**{**t.columns(), "next_state": chained}))
        w.write_episode(t)
    assert open_dataset(tmp_path / "ds").manifest.episodes == 1
