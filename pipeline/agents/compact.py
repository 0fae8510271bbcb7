"""Compact rows for the planner, and the reverse stencil influence.

`rows.build_rows` fills a dense 3^k stencil per row; most of it is zero (a
row of `mc3d` has about 21 non-zero entries of 81). The planner reads compact
lists instead: per (a, x) the successors other than x itself (stencil and
far entries together), their probabilities, and the self-probability apart,
so that a backup can solve the self-loop exactly.

When V(y) changes, the planner pushes the change to y's predecessors: the
states x = y - o of the stencil whose rows give y some probability. Per y
they are kept as a short list (`inf_n[y]` entries, about 31 of 81 offsets on
`mc3d`): the predecessor `inf_x[y, k]`, its offset `inf_o[y, k]` and
`inf_p[y, k, a] = P(y | x, a)`, sorted by offset. A backup reads one short
contiguous block instead of the whole dense stencil (docs/performance.md).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.rows import RowStats, Stencil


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


@nb.njit(cache=True)
def extent_for(entries: int) -> int:
    """The extent a state whose rows have `entries` entries in all gets: room for them to grow by half."""
    return entries + entries // 2 + 2 if entries > 0 else 0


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


class Influence(NamedTuple):
    """Every state's stencil predecessors, allocated by state where it has any (as the rows are)."""

    slot: np.ndarray
    """(N,) y's block of the pool, -1 while y has no predecessor."""
    p: np.ndarray
    """(M, 3^k, A) P(y | x, a) of y's k-th predecessor x."""
    x: np.ndarray
    """(M, 3^k) int32 that predecessor."""
    o: np.ndarray
    """(M, 3^k) int32 its stencil offset (the list is sorted by it)."""
    pos: np.ndarray
    """(M, 3^k) int16 where offset o sits in y's list, -1: not in it."""
    n: np.ndarray
    """(N,) predecessors listed."""
    used: np.ndarray
    """(1,) pool blocks in use."""
    dirty: np.ndarray
    """(1 + 2N,) states whose lists may hold all-zero entries: a count, flags, the states."""


@nb.njit(cache=True)
def update_influence(xs, a, rows: CompactRows, inf: Influence, clear: bool) -> None:
    """Write (or, with `clear`, zero) P(y | x, a) in y's predecessor list for the stencil entries of (x, a).

    Called with `clear` on the old compact rows before they are rewritten, then on the new ones, so
    only the entries that were or become non-zero are touched. A new predecessor is inserted in offset
    order (a y listed for the first time takes a pool block: the caller leaves enough free); clearing
    only zeroes, and marks y `dirty` for `prune_influence`.
    """
    n_states, dirty = inf.n.shape[0], inf.dirty
    for x in xs:
        s = rows.row_start[x, a]
        for j in range(rows.row_n[x, a]):
            o = rows.row_off[s + j]
            if o < 0:
                continue
            y = rows.row_idx[s + j]
            b = inf.slot[y]
            k = inf.pos[b, o] if b >= 0 else -1
            if clear:
                if k >= 0:
                    inf.p[b, k, a] = 0.0
                    if not dirty[1 + y]:
                        dirty[1 + y] = 1
                        dirty[1 + n_states + dirty[0]] = y
                        dirty[0] += 1
                continue
            if b < 0:
                b = inf.used[0]
                inf.slot[y] = b
                inf.used[0] = b + 1
            if k < 0:
                k = _insert(inf, b, inf.n[y], x, o)
                inf.n[y] += 1
            inf.p[b, k, a] = rows.row_p[s + j]


@nb.njit(cache=True)
def _insert(inf: Influence, b: int, n: int, x: int, o: int) -> int:
    """Insert predecessor x at offset o into the n-entry list in block b, in offset order; its index."""
    k = n
    while k > 0 and inf.o[b, k - 1] > o:
        inf.p[b, k] = inf.p[b, k - 1]
        inf.x[b, k], inf.o[b, k] = inf.x[b, k - 1], inf.o[b, k - 1]
        inf.pos[b, inf.o[b, k]] = k
        k -= 1
    inf.p[b, k] = 0.0
    inf.x[b, k], inf.o[b, k] = x, o
    inf.pos[b, o] = k
    return k


@nb.njit(cache=True)
def prune_influence(inf: Influence) -> None:
    """Drop the predecessors whose every action went to zero from the lists of the `dirty` states."""
    n_states, n_actions, dirty = inf.n.shape[0], inf.p.shape[2], inf.dirty
    for i in range(dirty[0]):
        y = dirty[1 + n_states + i]
        dirty[1 + y] = 0
        b = inf.slot[y]
        kept = 0
        for k in range(inf.n[y]):
            empty = True
            for c in range(n_actions):
                empty &= inf.p[b, k, c] == 0.0
            if empty:
                inf.pos[b, inf.o[b, k]] = -1
                continue
            if kept != k:
                inf.p[b, kept] = inf.p[b, k]
                inf.x[b, kept], inf.o[b, kept] = inf.x[b, k], inf.o[b, k]
                inf.pos[b, inf.o[b, kept]] = kept
            kept += 1
        inf.n[y] = kept
    dirty[0] = 0


def empty_influence(n: int, width: int, n_actions: int, blocks: int = 0) -> Influence:
    """Empty predecessor lists of n states, with a pool of `blocks` blocks (`grow_influence` adds more)."""
    return grow_influence(
        Influence(
            np.full(n, -1, dtype=np.int64), np.zeros((0, width, n_actions)), np.zeros((0, width), np.int32),
            np.zeros((0, width), np.int32), np.zeros((0, width), np.int16), np.zeros(n, dtype=np.int64),
            np.zeros(1, dtype=np.int64), np.zeros(1 + 2 * n, dtype=np.int64),
        ),
        blocks,
    )  # fmt: skip


def grow_influence(inf: Influence, blocks: int) -> Influence:
    """The same lists with `blocks` more pool blocks."""
    more = ((0, blocks), (0, 0))
    return inf._replace(
        p=np.pad(inf.p, (*more, (0, 0))), x=np.pad(inf.x, more), o=np.pad(inf.o, more),
        pos=np.pad(inf.pos, more, constant_values=-1),
    )  # fmt: skip
