"""Small real datasets, recorded once per test session; tests that damage one work on a copy."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pipeline.commands.record import RecordConfig, record
from pipeline.store.schema import TupleArrays
from pipeline.tasks.spec import TaskSpec

RECIPES = {
    # name: (task, agent, episodes, seed)
    "goal": ("mc2d-highpower", "bang-bang", 3, 0),  # short episodes that reach the goal
    "random2d": ("mc2d-standard", "random", 2, 0),  # two 500-step truncated episodes
    "random3d": ("mc3d", "random", 2, 1),
}


@pytest.fixture(scope="session")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("datasets")
    out = {}
    for name, (task, agent, episodes, seed) in RECIPES.items():
        out[name] = root / name
        record(
            RecordConfig(out=out[name], task=task, agent=agent, episodes=episodes, seed=seed, progress=False)
        )
    return out


@pytest.fixture
def copy(datasets: dict[str, Path], tmp_path: Path) -> Callable[[str], Path]:
    """`copy(name)`: a private copy of a session dataset, free to damage."""

    def make(name: str) -> Path:
        dst = tmp_path / name
        shutil.copytree(datasets[name], dst)
        return dst

    return make


def valid_tuples(task: TaskSpec, n_episodes: int, length: int, seed: int) -> TupleArrays:
    """Random tuples that pass every content check of `task`: states inside the ranges and short of the
    goal, next_state chained to state, every episode (shorter than the step limit) ends at the goal."""
    rng = np.random.default_rng(seed)
    n = n_episodes * length
    episode = np.repeat(np.arange(n_episodes, dtype=np.int32), length)
    high = task.high.copy()
    goal = dict(task.goal or ())
    for name, threshold in goal.items():
        high[task.index(name)] = threshold - 1e-3
    states = rng.uniform(task.low, high, size=(n + n_episodes, task.n_dims))
    rows = np.arange(n) + episode  # each episode owns length + 1 consecutive states
    ends = np.arange(1, n_episodes + 1) * (length + 1) - 1
    for name, threshold in goal.items():
        states[ends, task.index(name)] = (threshold + task.variables[task.index(name)].high) / 2
    last = np.zeros(n, dtype=bool)
    last[length - 1 :: length] = True
    return TupleArrays(
        episode=episode,
        step=np.tile(np.arange(length, dtype=np.int32), n_episodes),
        state=states[rows],
        action=rng.integers(0, task.n_actions, n).astype(np.int8),
        reward=np.full(n, task.reward_range[0]),
        next_state=states[rows + 1],
        terminated=last.copy(),
        truncated=np.zeros(n, dtype=bool),
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "crash_matrix_large: the large crash matrix, run only when selected with -m"
    )
