"""The source task's recorded instances as the mapping stage sees them: typed column arrays.

`SourceInstances` holds references to the arrays it is given (for a dataset,
the store's memory-mapped columns); it never copies them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.store.schema import TupleArrays
from pipeline.tasks.spec import TaskSpec


@dataclass(frozen=True)
class SourceInstances:
    """n recorded source instances `(s, a, r, s', terminated)` of one task, column by column."""

    task: TaskSpec
    """The task they were recorded in."""
    state: np.ndarray
    """(n, d) float: states, raw coordinates of `task`, in its variable order."""
    action: np.ndarray
    """(n,) int: action indices of `task`."""
    reward: np.ndarray
    """(n,) float."""
    next_state: np.ndarray
    """(n, d) float: successors."""
    terminated: np.ndarray
    """(n,) bool: the instance ended its episode at the goal."""
    origin: str = "the source"
    """Where they came from (a dataset path), for messages."""

    def __post_init__(self) -> None:
        n, d = len(self.action), self.task.n_dims
        for name in ("state", "next_state"):
            shape = np.shape(getattr(self, name))
            if len(shape) != 2 or shape != (n, d):
                raise ValueError(
                    f"{self.origin}: {name} has shape {shape}, expected ({n}, {d}) for task {self.task.id!r}"
                )
        for name in ("reward", "terminated"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(
                    f"{self.origin}: {name} has shape {np.shape(getattr(self, name))}, expected ({n},)"
                )
        if n and not np.issubdtype(np.asarray(self.action).dtype, np.integer):
            raise ValueError(f"{self.origin}: action must hold integer action indices")
        if n and (int(self.action.min()) < 0 or int(self.action.max()) >= self.task.n_actions):
            raise ValueError(
                f"{self.origin}: action indices span {int(self.action.min())}..{int(self.action.max())}, "
                f"but task {self.task.id!r} has actions 0..{self.task.n_actions - 1}"
            )

    @classmethod
    def of(cls, task: TaskSpec, arrays: TupleArrays, origin: str = "the source") -> SourceInstances:
        """From the store's `TupleArrays` (or anything with the same columns), holding its arrays."""
        return cls(
            task, arrays.state, arrays.action, arrays.reward, arrays.next_state, arrays.terminated, origin
        )

    @property
    def n(self) -> int:
        """Number of instances."""
        return len(self.action)


def from_dataset(path: Path | str) -> SourceInstances:
    """The instances of a recorded dataset folder, memory-mapped by the store (no copy).

    The task is the one the dataset's manifest names.
    """
    from pipeline.store import open_dataset

    dataset = open_dataset(Path(path))
    return SourceInstances.of(dataset.manifest.task, dataset.arrays(), origin=f"dataset {path}")
