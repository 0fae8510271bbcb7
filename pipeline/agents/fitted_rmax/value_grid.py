"""Fitted R-MAX's value function over its grid, for drawing: what `FittedRMaxAgent.value_snapshot()` returns.

The fields are those `replay.snapshot.ValueSnapshot` reads (this package does
not import `replay`): the grid's variables and axes in raw units, Q at every
grid point and action, which (x, a) are known and which use source
(TIMBREL) instances, and the source instances used in the episode, in the
target task's raw coordinates. Building one reads the model's arrays and
copies them; it never touches what the agent learns from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.agents.fitted_rmax.model import FittedModel


@dataclass(frozen=True)
class ValueGrid:
    """Q, known and source flags over the grid; the source instances used in the episode."""

    variables: tuple[str, ...]
    """The task's variable names: the leading dimensions of `q`, in that order."""
    axes: tuple[np.ndarray, ...]
    """Grid points of each variable, increasing, raw units."""
    q: np.ndarray
    """(*grid, n_actions) action values; V_max where (x, a) is unknown."""
    known: np.ndarray
    """(*grid, n_actions) bool: the model of (x, a) has enough weight (own plus source instances)."""
    from_source: np.ndarray
    """(*grid, n_actions) bool: the model of (x, a) uses source instances now."""
    source_states: np.ndarray
    """(m, d) distinct source instances used in the episode, target raw coordinates (m = 0: none)."""
    source_actions: np.ndarray
    """(m,) their target action indices."""


def value_grid(model: FittedModel, q_flat: np.ndarray, used: np.ndarray) -> ValueGrid:
    """The snapshot of `model` with grid action values `q_flat` (size, n_actions).

    `used` (n_actions, size) is how many source instances each row used in
    the episode (the first `used[a, x]` of row (a, x)'s fetched ones).
    """
    task, grid = model.task, model.grid
    shape = (*(int(p) for p in grid.points), task.n_actions)
    axes = tuple(
        low + np.linspace(0.0, 1.0, int(p)) * (high - low)
        for low, high, p in zip(task.low, task.high, grid.points, strict=True)
    )
    states, actions = _used_sources(model, used)
    return ValueGrid(
        variables=tuple(task.variable_names),
        axes=axes,
        q=np.ascontiguousarray(q_flat).reshape(shape),
        known=np.ascontiguousarray(model.row_stats.known.T).reshape(shape),
        from_source=np.ascontiguousarray(model.row_stats.nsrc.T > 0).reshape(shape),
        source_states=states,
        source_actions=actions,
    )


def _used_sources(model: FittedModel, used: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct (state, action) source instances among the first `used[a, x]` of every row."""
    d = model.task.n_dims
    if model.source is None or not used.any():
        return np.zeros((0, d)), np.zeros(0, dtype=np.int64)
    slots = np.arange(model.fetched.idx.shape[2])
    mask = slots[None, None, :] < used[:, :, None]
    actions = np.broadcast_to(np.arange(used.shape[0])[:, None, None], mask.shape)[mask]
    states = model.src_pool.state[model.fetched.idx[mask]]
    # np.unique(rows, axis=0), done as a lexsort and a comparison with the previous row: the same rows
    # in the same order, several times faster on the million slots of the `original` preset's grid.
    rows = np.column_stack([actions, states])[np.lexsort((*states.T[::-1], actions))]
    rows = rows[np.r_[True, (rows[1:] != rows[:-1]).any(axis=1)]]
    return model.task.unscale(rows[:, 1:]), rows[:, 0].astype(np.int64)
