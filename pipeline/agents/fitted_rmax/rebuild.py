"""One step's model update in one compiled call: a new instance's lists, then the rows it changed.

A step's update has seven parts (the nearest-first lists, the far index out
and in, the dense rows, the predecessor lists out, the compact rows, the
predecessor lists in). Called one by one from Python, each would cost
microseconds (docs/performance.md); `update_rows` runs them from compiled
code, in that order. It takes its named structures as plain tuples and names
them again first thing (`plain.py`).

Where a table runs short (a far list, the far index, the compact rows' pool,
the predecessor lists' pool) or the source must be asked (Python code), the
call stops at a phase boundary and returns the phase; the model makes room,
or fetches, and calls again from that phase. Every phase either completes or
leaves the tables as they were, so a resumed call does exactly what one call
with enough room would have done.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax import farindex
from pipeline.agents.fitted_rmax.averager import Lists, insert_instance
from pipeline.agents.fitted_rmax.buckets import BucketArrays
from pipeline.agents.fitted_rmax.compact import CompactRows, compact_rows
from pipeline.agents.fitted_rmax.grid import GridArrays
from pipeline.agents.fitted_rmax.influence import Influence, influence_room, prune_influence, update_influence
from pipeline.agents.fitted_rmax.own_instances import Observed, store_instance
from pipeline.agents.fitted_rmax.rows import (
    InstanceArrays,
    RowParams,
    RowStats,
    SourceRows,
    Stencil,
    action_stats,
    build_rows,
)


class UpdateParams(NamedTuple):
    """The model's parameters, as the update reads them."""

    b2: float
    """b^2 of the Gaussian weight."""
    min_fraction: float
    """An instance adding less than this fraction of the weight so far ends the nearest-first list."""
    min_weight: float
    """Instances weighing less never count."""
    threshold: float
    """Total weight that makes (x, a) known."""
    max_src: int
    """At most this many source instances per row."""
    has_source: bool
    """Whether rows short of the threshold are offered source instances."""
    low: np.ndarray
    """(k,) the task's lower bounds: instances are scaled by (s - low) / span."""
    span: np.ndarray
    """(k,) high - low."""
    cells: int
    """The own instances' bucket cells per variable."""
    gamma: float
    """The discount (`rows.RowParams.gamma`)."""


class StepRows(NamedTuple):
    """The rows one call rebuilds, beside their dense form (`rows.Stencil`)."""

    xs: np.ndarray
    """(N,) the rows being rebuilt, xs[:m]."""
    changed: np.ndarray
    """(N,) those that changed for planning, changed[:u]."""
    replan: np.ndarray
    """(N,) bool: a row may have changed for planning."""


INSERT = 0
"""Offer the new instance to the grid points' lists; the points it changes are the rows to rebuild."""
FETCH = 1
"""Some of those rows need their source instances fetched first (the model does it, then resumes)."""
START = 2
"""Clear the replan flags and drop the rows' far entries from the far index."""
BUILD = 3
"""Rebuild the dense rows (stops if a far list overflows: the model widens the scratch)."""
FAR = 4
"""Add the new far entries to the far index (stops if it is too narrow)."""
COMPACT = 5
"""Write the compact rows, clearing their old predecessor entries (stops if the pool is short)."""
INFLUENCE = 6
"""Write the new predecessor entries (stops if their pool is short) and prune the emptied ones."""
DONE = 7


@nb.njit(cache=True)
def update_rows(
    phase, a, m, inst, obs_t, lists_t, own_t, index_t, fetched_t, pool_t, grid_t, stats_t, rows_t, inf_t,
    far_t, dense_t, step_t, params_t,
):  # fmt: skip
    """Run action a's update from `phase` on; return (phase stopped at or DONE, rows, u, v).

    Each `*_t` is a named structure as a plain tuple: obs_t an `Observed`, the instance that INSERT
    stores as number `inst` of action a (`own_instances.store_instance`; `claim` made room); lists_t
    action a's `Lists`; own_t and index_t its own `InstanceArrays` and `BucketArrays`; fetched_t the
    `SourceRows` and pool_t the `InstanceArrays` of the pool they point into; grid_t `GridArrays`;
    stats_t `RowStats` by action; rows_t `CompactRows`; inf_t `Influence`; far_t `farindex.FarIndex`;
    dense_t a `Stencil` and step_t `StepRows` of at least `m` rows; params_t `UpdateParams`.

    The rows are xs[:m] (INSERT writes them). At DONE, u is how many of them changed for planning,
    listed in changed[:u]; a stop says what is short: FETCH (u, v unused), BUILD (the far list),
    FAR (u: the far index width needed, v: new blocks), COMPACT (u: the rows' heap end needed), INFLUENCE
    (u: the predecessor heap's end needed).
    """
    lists, own, params = Lists(*lists_t), InstanceArrays(*own_t), UpdateParams(*params_t)
    fetched, grid, step = SourceRows(*fetched_t), GridArrays(*grid_t), StepRows(*step_t)
    if phase == INSERT:
        store_instance(own, BucketArrays(*index_t), params.cells, inst, Observed(*obs_t), params.low,
                       params.span, grid.period)  # fmt: skip
        m = insert_instance(
            grid.states, own.state[inst], inst, params.b2, params.min_fraction, params.min_weight, lists,
            step.xs, grid.period,
        )  # fmt: skip
        if params.has_source and _needs_source(step.xs[:m], fetched.cnt[a], lists.wsum, params.threshold):
            return FETCH, m, 0, 0
        phase = START
    xs, changed, replan = step.xs[:m], step.changed, step.replan
    rows, inf, far_index = CompactRows(*rows_t), Influence(*inf_t), farindex.FarIndex(*far_t)
    n_actions = rows.row_n.shape[1]
    if phase <= START:
        replan[xs] = False
        farindex.remove(xs, a, n_actions, rows, far_index)
    dense = Stencil(*dense_t)
    stats = action_stats(RowStats(*stats_t), a)
    if phase <= BUILD:
        row_params = RowParams(params.b2, params.threshold, params.max_src, fetched.round[a], params.gamma)
        src_cnt, src_idx, pool = fetched.cnt[a], fetched.idx[a], InstanceArrays(*pool_t)
        if build_rows(xs, grid, lists, own, src_cnt, src_idx, pool, row_params, dense, stats, replan) >= 0:
            return BUILD, m, 0, 0
    if phase <= FAR:
        width, blocks = farindex.add(xs, a, n_actions, dense.far_idx, dense.far_p, far_index)
        if width > 0:
            return FAR, m, width, blocks
    n_changed = _changed(xs, replan, changed)
    if phase <= COMPACT:
        update_influence(changed[:n_changed], a, rows, inf, True)
        width, blocks = compact_rows(a, xs, dense, stats, grid.neighbours, grid.center, rows)
        if width != 0 or blocks != 0:
            return COMPACT, m, width, blocks
    end = influence_room(changed[:n_changed], a, rows, inf)
    if end > 0:
        return INFLUENCE, m, end, 0
    update_influence(changed[:n_changed], a, rows, inf, False)
    prune_influence(inf)
    return DONE, m, n_changed, 0


@nb.njit(cache=True)
def _needs_source(xs, src_cnt, wsum, threshold) -> bool:
    """Whether a row of xs has not fetched its source instances yet and its own weight is short."""
    for x in xs:  # noqa: SIM110  (a loop that numba compiles)
        if src_cnt[x] < 0 and wsum[x] < threshold:
            return True
    return False


@nb.njit(cache=True)
def _changed(xs, replan, out) -> int:
    """Write the rows of xs that may have changed for planning to out[:n]; return n."""
    n = 0
    for x in xs:
        if replan[x]:
            out[n] = x
            n += 1
    return n


def dense_scratch(rows: int, width: int, far: int) -> Stencil:
    """Scratch for `rows` dense rows of `width` stencil entries and `far` far entries."""
    return Stencil(np.zeros((rows, width)), np.full((rows, far), -1, np.int64), np.zeros((rows, far)))
