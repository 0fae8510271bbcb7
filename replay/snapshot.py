"""What replay needs from a learner's value function: the optional `value_snapshot()` protocol.

An agent that has a method `value_snapshot()` returning an object with the
attributes of `ValueSnapshot` gets its value function, its known / optimistic
/ source map and the source instances it used drawn once per episode. Any
object with these attributes will do (the agent need not import `replay`);
`Snapshot` is a ready-made frozen dataclass.

Fitted R-MAX computes action values at a finite grid of sample states; the grid
is the product of one axis of points per state variable:

- `variables`: the names of the grid's dimensions (each TaskSpec variable once);
- `axes`: the grid points of each dimension, increasing, in raw units;
- `q`: (*grid, n_actions) action values at the grid points;
- `known`: (*grid, n_actions) bool, the model of (x, a) has enough weight (its
  own instances plus any source instances); where False the learner is optimistic;
- `from_source`: (*grid, n_actions) bool, source instances were used for (x, a);
- `source_states` (m, d) and `source_actions` (m,): the source instances used
  this episode, already translated into the target task's raw state order and
  action indices (empty arrays when there is no transfer).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pipeline.tasks.spec import TaskSpec

OPTIMISTIC, KNOWN, SOURCE = 0, 1, 2
STATUS_CLASSES: tuple[tuple[int, str, tuple[int, int, int]], ...] = (
    (OPTIMISTIC, "optimistic", (230, 170, 40)),
    (KNOWN, "known", (40, 110, 200)),
    (SOURCE, "filled by source instances", (60, 180, 90)),
)
"""Class id, label and colour of each (x, a) status drawn in the status images."""


class ValueSnapshot(Protocol):
    """A learner's value function over its grid, at the end of an episode (see the module docstring)."""

    @property
    def variables(self) -> tuple[str, ...]: ...
    @property
    def axes(self) -> tuple[np.ndarray, ...]: ...
    @property
    def q(self) -> np.ndarray: ...
    @property
    def known(self) -> np.ndarray: ...
    @property
    def from_source(self) -> np.ndarray: ...
    @property
    def source_states(self) -> np.ndarray: ...
    @property
    def source_actions(self) -> np.ndarray: ...


class HasValueSnapshot(Protocol):
    """An agent whose value function replay can draw."""

    def value_snapshot(self) -> ValueSnapshot: ...


@dataclass(frozen=True)
class Snapshot:
    """A concrete `ValueSnapshot`."""

    variables: tuple[str, ...]
    """Names of the grid dimensions, in the order of the leading dimensions of `q`."""
    axes: tuple[np.ndarray, ...]
    """Increasing grid points of each dimension, raw units."""
    q: np.ndarray
    """(*grid, n_actions) action values."""
    known: np.ndarray
    """(*grid, n_actions) bool: enough weight to trust the model of (x, a)."""
    from_source: np.ndarray
    """(*grid, n_actions) bool: source instances were used for (x, a)."""
    source_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """(m, d) source instances used this episode, target raw coordinates in task order."""
    source_actions: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(m,) their target action indices."""


def check_snapshot(task: TaskSpec, snap: ValueSnapshot) -> None:
    """Raise a `ValueError` saying what is wrong when `snap` does not fit `task`."""
    where = f"value_snapshot() for task {task.id!r}"
    if sorted(snap.variables) != sorted(task.variable_names):
        raise ValueError(
            f"{where}: variables {list(snap.variables)} must name each of {list(task.variable_names)} once"
        )
    grid = tuple(len(a) for a in snap.axes)
    if len(grid) != len(snap.variables):
        raise ValueError(f"{where}: {len(snap.axes)} axes for {len(snap.variables)} variables")
    expected = (*grid, task.n_actions)
    for name in ("q", "known", "from_source"):
        shape = np.shape(getattr(snap, name))
        if shape != expected:
            raise ValueError(f"{where}: {name} has shape {shape}, expected (*grid, n_actions) = {expected}")
    m = len(snap.source_actions)
    if m and np.shape(snap.source_states) != (m, task.n_dims):
        raise ValueError(
            f"{where}: source_states has shape {np.shape(snap.source_states)}, expected ({m}, {task.n_dims})"
        )


def nearest(points: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Index of the grid point nearest to each value (points increasing)."""
    points = np.asarray(points, dtype=np.float64)
    right = np.clip(np.searchsorted(points, values), 1, len(points) - 1) if len(points) > 1 else None
    if right is None:
        return np.zeros(np.shape(values), dtype=np.int64)
    left = right - 1
    return np.where(np.abs(values - points[left]) <= np.abs(points[right] - values), left, right)


def slice_plane(
    snap: ValueSnapshot,
    u: str,
    v: str,
    u_values: np.ndarray,
    v_values: np.ndarray,
    rest: Mapping[str, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """V = max_a Q and the status sampled at plane pixels (nearest grid point), other variables fixed.

    The other variables are held at `rest[name]` (default zero: the velocity
    slice of the 3D Mountain Car tasks' position plane).

    Returns V (len(v_values), len(u_values)) and the status class ids
    (len(v_values), len(u_values), n_actions) (`OPTIMISTIC`, `KNOWN`,
    `SOURCE`). Both are computed on the grid first and then sampled: the grid is much
    smaller than the image.
    """
    index: list[np.ndarray | int] = []
    for name, axis in zip(snap.variables, snap.axes, strict=True):
        if name == u:
            index.append(nearest(axis, u_values)[None, :])
        elif name == v:
            index.append(nearest(axis, v_values)[:, None])
        else:
            at = 0.0 if rest is None else rest.get(name, 0.0)
            index.append(int(nearest(axis, np.full(1, at))[0]))
    where = tuple(index)
    value = np.asarray(snap.q).max(axis=-1)[where]
    known = np.asarray(snap.known, dtype=bool)
    source = np.asarray(snap.from_source, dtype=bool)
    status = np.where(known, np.where(source, SOURCE, KNOWN), OPTIMISTIC).astype(np.uint8)
    return value, status[where]


def values_at(snap: ValueSnapshot, task: TaskSpec, states: np.ndarray) -> np.ndarray:
    """V = max_a Q at each raw state (n, d) in task order, read at the nearest grid point."""
    states = np.atleast_2d(np.asarray(states, dtype=np.float64))
    grid = zip(snap.variables, snap.axes, strict=True)
    where = tuple(nearest(axis, states[:, task.index(name)]) for name, axis in grid)
    return np.asarray(np.asarray(snap.q).max(axis=-1)[where], dtype=np.float64)
