"""One step's model update in one compiled call: a new instance's lists, then the rows it changed.

A step's update has seven parts (the nearest-first lists, the far index out
and in, the dense rows, the predecessor lists out, the compact rows, the
predecessor lists in). Called one by one from Python, each would hand numba
its NamedTuples of arrays anew, which costs microseconds per call
(docs/performance.md); `update_rows` runs them from compiled code, in that
order, taking its arrays as plain tuples.

Where a table runs short (a far list, the far index, the compact rows' pool,
the predecessor lists' pool) or the source must be asked (Python code), the
call stops at a phase boundary and returns the phase; the model makes room,
or fetches, and calls again from that phase. Every phase either completes or
leaves the tables as they were, so a resumed call does exactly what one call
with enough room would have done.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax import farindex
from pipeline.agents.fitted_rmax.averager import Lists, insert_instance
from pipeline.agents.fitted_rmax.compact import CompactRows, compact_rows
from pipeline.agents.fitted_rmax.influence import Influence, influence_room, prune_influence, update_influence
from pipeline.agents.fitted_rmax.own_instances import store_instance
from pipeline.agents.fitted_rmax.rows import InstanceArrays, RowGrid, RowParams, RowStats, Stencil, build_rows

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
def update_rows(phase, a, m, inst, raw, lists_t, own_t, src_t, model_t, scratch_t, params):
    """Run action a's update from `phase` on; return (phase stopped at or DONE, rows, u, v).

    INSERT stores instance `inst` of action a first, raw = (s, s', low, span, r, terminated)
    (`own_instances.store_instance`; `claim` made room).

    lists_t: (slot, cap, idx, dist, cnt, wsum, reach2, used, K), idx and dist action a's heap, K the
    lists' capacity, the others by action; own_t: action a's `ActionInstances.arrays()`; src_t:
    (src_cnt, src_idx, state, delta, reward, term, round), src_cnt, src_idx and round by action,
    the others the pool of source instances that src_idx points into; model_t: (grid, stats by
    action, `CompactRows`, `Influence`, `farindex.FarIndex`) as tuples, grid = (states, coords,
    points, strides, neighbours, center); scratch_t: (P, far_idx, far_p, xs, changed, replan), at
    least `m` rows; params: (b^2, min_fraction, min_weight, threshold, max_source_instances,
    has_source).

    The rows are xs[:m] (INSERT writes them). At DONE, u is how many of them changed for planning,
    listed in changed[:u]; a stop says what is short: FETCH (u, v unused), BUILD (the far list),
    FAR (u: the far index width needed, v: new blocks), COMPACT (u: the rows' heap end needed), INFLUENCE
    (u: the predecessor heap's end needed).
    """
    slot, cap, lst_idx, lst_dist, cnt, wsum, reach2, used, k = lists_t
    lists = Lists(slot[a], cap[a], lst_idx, lst_dist, cnt[a], wsum[a], reach2[a], used[a : a + 1], k)
    grid_t, stats_t, rows_t, inf_t, rev_t = model_t
    P, far_idx, far_p, xs_buf, changed, replan = scratch_t
    b2, min_fraction, min_weight, threshold, max_src, has_source = params
    if phase == INSERT:
        store_instance(own_t, inst, raw)
        m = insert_instance(grid_t[0], own_t[0][inst], inst, b2, min_fraction, min_weight, lists, xs_buf)
        if has_source and _needs_source(xs_buf[:m], src_t[0][a], lists.wsum, threshold):
            return FETCH, m, 0, 0
        phase = START
    xs = xs_buf[:m]
    rows, inf = CompactRows(*rows_t), Influence(*inf_t)
    far_index = farindex.FarIndex(*rev_t)
    n_actions = rows.row_n.shape[1]
    if phase <= START:
        replan[xs] = False
        farindex.remove(xs, a, n_actions, rows, far_index)
    dense = Stencil(P, far_idx, far_p)
    stats = RowStats(stats_t[0][a], stats_t[1][a], stats_t[2][a], stats_t[3][a])
    if phase <= BUILD:
        own = InstanceArrays(own_t[0], own_t[1], own_t[2], own_t[3])
        src = InstanceArrays(src_t[2], src_t[3], src_t[4], src_t[5])
        grid = RowGrid(grid_t[0], grid_t[1], grid_t[2], grid_t[3])
        row_params = RowParams(b2, threshold, max_src, src_t[6][a])
        src_cnt, src_idx = src_t[0][a], src_t[1][a]
        if build_rows(xs, grid, lists, own, src_cnt, src_idx, src, row_params, dense, stats, replan) >= 0:
            return BUILD, m, 0, 0
    if phase <= FAR:
        width, blocks = farindex.add(xs, a, n_actions, far_idx, far_p, far_index)
        if width > 0:
            return FAR, m, width, blocks
    n_changed = _changed(xs, replan, changed)
    if phase <= COMPACT:
        update_influence(changed[:n_changed], a, rows, inf, True)
        width, blocks = compact_rows(a, xs, dense, stats, grid_t[4], grid_t[5], rows)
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


def dense_scratch(rows: int, width: int, far: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, far_idx, far_p) for `rows` dense rows of `width` stencil entries and `far` far entries."""
    return np.zeros((rows, width)), np.full((rows, far), -1, np.int64), np.zeros((rows, far))
