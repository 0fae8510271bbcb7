"""Fixtures for the replay tests: every recording a test writes is checked by `rerun rrd verify`."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import pipeline
from pipeline.core.agent import Transition
from pipeline.core.loop import EpisodeResult
from pipeline.store.schema import TupleArrays
from replay.snapshot import Snapshot
from replay.viewer import verify


@pytest.fixture
def rrd(tmp_path: Path) -> Iterator[Callable[[str], Path]]:
    """Hands out recording paths; at teardown every one that was written must pass `rerun rrd verify`."""
    paths: list[Path] = []

    def new(name: str) -> Path:
        paths.append(tmp_path / name)
        return paths[-1]

    yield new
    written = [p for p in paths if p.exists()]
    assert written, "the test wrote no recording"
    for path in written:
        verify(path)


def columns(path: Path, entity: str) -> dict[str, list]:
    """Every column of an entity's temporal chunks, concatenated (in file order)."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == f"/{entity}":
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                out.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


class TupleRecorder:
    """A runner hook that keeps every transition, to build `TupleArrays` and to compare with recordings."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, int, Transition]] = []

    def on_transition(self, episode: int, step: int, transition: Transition) -> None:
        self.rows.append((episode, step, transition))

    def on_episode_end(self, result: EpisodeResult, agent: object) -> None:
        pass

    def tuples(self) -> TupleArrays:
        ts = [t for _, _, t in self.rows]
        return TupleArrays(
            episode=np.array([e for e, _, _ in self.rows]),
            step=np.array([s for _, s, _ in self.rows]),
            state=np.array([t.state for t in ts]),
            action=np.array([t.action for t in ts]),
            reward=np.array([t.reward for t in ts]),
            next_state=np.array([t.next_state for t in ts]),
            terminated=np.array([t.terminated for t in ts]),
            truncated=np.array([t.truncated for t in ts]),
        )


class SnapshotAgent:
    """Bang-bang behaviour plus a fake Fitted R-MAX `value_snapshot()` over a small grid.

    Q grows with every velocity (so the value image is brighter at the top);
    (x, a) is known where the first position is >= 0 and filled by source
    instances where, in addition, the first velocity is > 0; three source
    instances are reported per episode.
    """

    name = "snapshot-fake"

    def __init__(self, task_id: str) -> None:
        from pipeline.agents.simple import BangBangAgent

        self.task = pipeline.tasks.get_spec(task_id)
        self.inner = BangBangAgent(self.task)
        self.calls = 0

    def act(self, state: np.ndarray) -> int:
        return self.inner.act(state)

    def observe(self, transition: Transition) -> None:
        pass

    def end_episode(self) -> dict[str, float]:
        return {"planning_sweeps": 7.0, **self.inner.end_episode()}

    def params(self) -> dict[str, object]:
        return {}

    def value_snapshot(self) -> Snapshot:
        self.calls += 1
        task = self.task
        variables = tuple(reversed(task.variable_names))  # any order: replay must go by name
        axes = tuple(np.linspace(task.low[task.index(n)], task.high[task.index(n)], 9) for n in variables)
        grids = np.meshgrid(*axes, indexing="ij")
        by_name = dict(zip(variables, grids, strict=True))
        velocity = np.sum([by_name[v.name] for v in task.variables if v.unit == "position/step"], axis=0)
        q = np.repeat((velocity * 100.0)[..., None], task.n_actions, axis=-1)
        first_x, first_v = task.variable_names[0], task.variable_names[1]
        known = np.repeat((by_name[first_x] >= 0)[..., None], task.n_actions, axis=-1)
        source = known & (by_name[first_v] > 0)[..., None]
        states = np.tile((task.low + task.high) / 2, (3, 1))
        return Snapshot(variables, axes, q, known, source, states, np.array([0, 1, 2]))
