"""Compact rows for the planner (the reverse stencil influence is `influence.py`).

`rows.build_rows` fills a dense 3^k stencil per row; most of it is zero (a
row of `mc3d` has about 21 non-zero entries of 81). The planner reads compact
lists instead: per (a, x) the successors other than x itself (stencil and
far entries together), their probabilities, and the self-probability apart,
so that a backup can solve the self-loop exactly.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import extent_for
from pipeline.agents.fitted_rmax.rows import RowStats, Stencil


class CompactRows(NamedTuple):
    """Every action's rows laid out by state, so that a backup of x reads one contiguous stretch.

    The entries live in one heap: x's rows, action by action, fill an extent of it that x gets when
    its rows first have entries and moves from (to the heap's end) when they outgrow it. Rows are
    short and uneven (at the `original` preset 6 entries on average, a few near the walls 90): a block
    per state as wide as the longest row was 94% padding.
    """

    row_start: np.ndarray
    """(N, A) where row (x, a)'s entries begin in the heap (`row_n[x, a]` of them)."""
    ext: np.ndarray
    """(N,) where x's extent begins, -1: none yet."""
    ext_cap: np.ndarray
    """(N,) its length (0: none)."""
    row_idx: np.ndarray
    """(H,) int32 successors other than x (per row: stencil, then far entries)."""
    row_p: np.ndarray
    """(H,) their probabilities."""
    row_off: np.ndarray
    """(H,) int32 stencil offset of an entry, -1 for far entries."""
    used: np.ndarray
    """(1,) the heap's end: entries past it are free."""
    row_n: np.ndarray
    """(N, A) entries in use."""
    pself: np.ndarray
    """(N, A) P(x | x, a)."""
    qrew: np.ndarray
    """(N, A) R(x, a)."""
    qknown: np.ndarray
    """(N, A) bool: (x, a) is known."""


def empty_compact_rows(n: int, n_actions: int) -> CompactRows:
    """The rows of n states, all empty, with an empty heap (`model.FittedModel` grows it)."""
    return CompactRows(
        row_start=np.zeros((n, n_actions), dtype=np.int64),
        ext=np.full(n, -1, dtype=np.int64),
        ext_cap=np.zeros(n, dtype=np.int64),
        row_idx=np.zeros(0, dtype=np.int32),
        row_p=np.zeros(0),
        row_off=np.zeros(0, dtype=np.int32),
        used=np.zeros(1, dtype=np.int64),
        row_n=np.zeros((n, n_actions), dtype=np.int64),
        pself=np.zeros((n, n_actions)),
        qrew=np.zeros((n, n_actions)),
        qknown=np.zeros((n, n_actions), dtype=np.bool_),
    )


@nb.njit(cache=True)
def compact_rows(
    a: int, xs: np.ndarray, dense: Stencil, stats: RowStats, nbr: np.ndarray, center: int, rows: CompactRows
) -> tuple[int, int]:
    """Write the compact rows (x, a), x in xs, from action a's `dense` rows (entry t: `xs[t]`).

    Returns (0, 0), or (the heap length needed, 1) when the heap is too short; nothing is written then.
    """
    P, far_idx, far_p = dense.P, dense.far_idx, dense.far_p
    row_n, n_actions = rows.row_n, rows.row_n.shape[1]
    end = rows.used[0]
    for t in range(xs.shape[0]):
        x = xs[t]
        total = _entries(P[t], far_idx[t], center) + row_n[x].sum() - row_n[x, a]
        if total > rows.ext_cap[x]:
            end += extent_for(total)
    if end > rows.row_idx.shape[0]:
        return end, 1
    # x's rows are gathered here (the new row a between the others), then written to its extent.
    width = n_actions * (P.shape[1] + far_idx.shape[1])
    b_idx, b_p, b_off = np.empty(width, np.int32), np.empty(width), np.empty(width, np.int32)
    for t in range(xs.shape[0]):
        x = xs[t]
        k = 0
        for c in range(n_actions):
            first = k
            if c == a:
                k = _dense_entries(P[t], far_idx[t], far_p[t], center, nbr[x], b_idx, b_p, b_off, k)
            else:
                st = rows.row_start[x, c]
                for j in range(row_n[x, c]):
                    b_idx[k], b_p[k], b_off[k] = (
                        rows.row_idx[st + j],
                        rows.row_p[st + j],
                        rows.row_off[st + j],
                    )
                    k += 1
            rows.row_start[x, c] = first  # relative until the extent is known
        if k > rows.ext_cap[x]:
            rows.ext[x] = rows.used[0]
            rows.ext_cap[x] = extent_for(k)
            rows.used[0] += rows.ext_cap[x]
        s = max(rows.ext[x], 0)
        rows.row_idx[s : s + k], rows.row_p[s : s + k], rows.row_off[s : s + k] = (
            b_idx[:k],
            b_p[:k],
            b_off[:k],
        )
        for c in range(n_actions):
            row_n[x, c] = (rows.row_start[x, c + 1] if c + 1 < n_actions else k) - rows.row_start[x, c]
        for c in range(n_actions):
            rows.row_start[x, c] += s
        rows.pself[x, a] = P[t, center]
        rows.qrew[x, a] = stats.rew[x]
        rows.qknown[x, a] = stats.known[x]
    return 0, 0


@nb.njit(cache=True)
def _dense_entries(P, far_idx, far_p, center, nbr, b_idx, b_p, b_off, k) -> int:
    """Append one dense row's compact entries (stencil offsets but x's, then far) at k; the new end."""
    for o in range(P.shape[0]):
        if o != center and P[o] != 0.0:
            b_idx[k], b_p[k], b_off[k] = nbr[o], P[o], o
            k += 1
    for j in range(far_idx.shape[0]):
        if far_idx[j] < 0:
            break
        b_idx[k], b_p[k], b_off[k] = far_idx[j], far_p[j], -1
        k += 1
    return k


@nb.njit(cache=True)
def repack(rows: CompactRows, row_idx: np.ndarray, row_p: np.ndarray, row_off: np.ndarray) -> int:
    """Copy every state's extent, in state order, into the new heap arrays, dropping the stretches
    extents moved away from; update the positions; return the new end. The rows are unchanged."""
    end = 0
    for x in range(rows.ext.shape[0]):
        if rows.ext[x] < 0:
            continue
        old, cap = rows.ext[x], rows.ext_cap[x]
        row_idx[end : end + cap] = rows.row_idx[old : old + cap]
        row_p[end : end + cap] = rows.row_p[old : old + cap]
        row_off[end : end + cap] = rows.row_off[old : old + cap]
        for c in range(rows.row_n.shape[1]):
            rows.row_start[x, c] += end - old
        rows.ext[x] = end
        end += cap
    return end


@nb.njit(cache=True)
def _entries(P: np.ndarray, far_idx: np.ndarray, center: int) -> int:
    """Entries of one dense row in its compact form: non-zero stencil offsets but x, and far entries."""
    n = 0
    for o in range(P.shape[0]):
        if o != center and P[o] != 0.0:
            n += 1
    for j in range(far_idx.shape[0]):
        if far_idx[j] < 0:
            break
        n += 1
    return n
