"""Small real datasets, recorded once per test session; tests that damage one work on a copy."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from pipeline.commands.record import RecordConfig, record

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
