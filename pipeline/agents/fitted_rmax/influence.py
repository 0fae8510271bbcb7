"""The reverse stencil influence: every state's stencil predecessors, for the planner.

When V(y) changes, the planner pushes the change to y's predecessors: the
states x = y - o of the stencil whose rows give y some probability. Per y
they are kept as a short list (`n[y]` entries; on `original` 8 on average of
81 offsets): the predecessor `x`, its offset `o` and `p[., a] = P(y | x, a)`,
sorted by offset, in an extent of one heap (`slot[y]` its start), so that a
backup reads one short contiguous stretch. A list that outgrows its extent
moves to the heap's end; a growing heap is repacked in state order. (A block
of all 81 offsets per state would be 90% empty: 323 MiB at the `original`
preset.)
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import extent_for, heap_size
from pipeline.agents.fitted_rmax.compact import CompactRows


class Influence(NamedTuple):
    """Every state's stencil predecessors, in extents of one heap where a state has any."""

    slot: np.ndarray
    """(N,) where y's list begins in the heap, -1 while y has none."""
    cap: np.ndarray
    """(N,) its extent's length."""
    p: np.ndarray
    """(H, A) P(y | x, a) of y's k-th predecessor x, entry slot[y] + k."""
    x: np.ndarray
    """(H,) int32 that predecessor."""
    o: np.ndarray
    """(H,) int32 its stencil offset (a list is sorted by it)."""
    pos: np.ndarray
    """(N, 3^k) int16 where offset o sits in y's list, -1: not in it."""
    n: np.ndarray
    """(N,) predecessors listed."""
    used: np.ndarray
    """(1,) the heap's end."""
    dirty: np.ndarray
    """(1 + 2N,) states whose lists may hold all-zero entries: a count, flags, the states."""
    need: np.ndarray
    """(1 + 2N,) new entries per state of the call in progress: a count, the counts, the states."""


@nb.njit(cache=True)
def influence_room(changed, a, rows: CompactRows, inf: Influence) -> int:
    """0 if the heap has room for the new predecessor entries of rows (x, a), x in changed, else the
    heap end they need. Counts the new entries per state into `need`, which `update_influence` uses
    (and clears) to move each list that outgrows its extent once, to one big enough."""
    n_states, need = inf.n.shape[0], inf.need
    for x in changed:
        s = rows.row_start[x, a]
        for j in range(s, s + rows.row_n[x, a]):
            o = rows.row_off[j]
            if o < 0:
                continue
            y = rows.row_idx[j]
            if inf.pos[y, o] < 0:
                if need[1 + y] == 0:
                    need[1 + n_states + need[0]] = y
                    need[0] += 1
                need[1 + y] += 1
    end = inf.used[0]
    for i in range(need[0]):
        y = need[1 + n_states + i]
        if inf.n[y] + need[1 + y] > inf.cap[y]:
            end += extent_for(inf.n[y] + need[1 + y])
    if end <= inf.x.shape[0]:
        return 0
    for i in range(need[0]):  # the caller grows the heap and asks again
        need[1 + need[1 + n_states + i]] = 0
    need[0] = 0
    return end


@nb.njit(cache=True)
def update_influence(xs, a, rows: CompactRows, inf: Influence, clear: bool) -> None:
    """Write (or, with `clear`, zero) P(y | x, a) in y's predecessor list for the stencil entries of (x, a).

    Called with `clear` on the old compact rows before they are rewritten, then on the new ones, so
    only the entries that were or become non-zero are touched. A new predecessor is inserted in offset
    order (`influence_room` first made room); clearing only zeroes, and marks y `dirty` for
    `prune_influence`.
    """
    n_states, dirty, need = inf.n.shape[0], inf.dirty, inf.need
    for x in xs:
        s = rows.row_start[x, a]
        for j in range(s, s + rows.row_n[x, a]):
            o = rows.row_off[j]
            if o < 0:
                continue
            y = rows.row_idx[j]
            k = inf.pos[y, o]
            if clear:
                if k >= 0:
                    inf.p[inf.slot[y] + k, a] = 0.0
                    if not dirty[1 + y]:
                        dirty[1 + y] = 1
                        dirty[1 + n_states + dirty[0]] = y
                        dirty[0] += 1
                continue
            if k < 0:
                if inf.n[y] + max(need[1 + y], 1) > inf.cap[y]:
                    _move(inf, y, extent_for(inf.n[y] + max(need[1 + y], 1)))
                need[1 + y] = 0
                k = _insert(inf, y, x, o)
            inf.p[inf.slot[y] + k, a] = rows.row_p[j]
    need[0] = 0


@nb.njit(cache=True)
def _move(inf: Influence, y: int, cap: int) -> None:
    """Give y's list a new extent of `cap` entries at the heap's end (the caller checked the room)."""
    old, new = inf.slot[y], inf.used[0]
    for k in range(inf.n[y]):
        inf.p[new + k] = inf.p[old + k]
        inf.x[new + k], inf.o[new + k] = inf.x[old + k], inf.o[old + k]
    inf.slot[y], inf.cap[y] = new, cap
    inf.used[0] = new + cap


@nb.njit(cache=True)
def _insert(inf: Influence, y: int, x: int, o: int) -> int:
    """Insert predecessor x at offset o into y's list (room for it), in offset order; its index."""
    b, k = inf.slot[y], inf.n[y]
    while k > 0 and inf.o[b + k - 1] > o:
        inf.p[b + k] = inf.p[b + k - 1]
        inf.x[b + k], inf.o[b + k] = inf.x[b + k - 1], inf.o[b + k - 1]
        inf.pos[y, inf.o[b + k]] = k
        k -= 1
    inf.p[b + k] = 0.0
    inf.x[b + k], inf.o[b + k] = x, o
    inf.pos[y, o] = k
    inf.n[y] += 1
    return k


@nb.njit(cache=True)
def prune_influence(inf: Influence) -> None:
    """Drop the predecessors whose every action went to zero from the lists of the `dirty` states."""
    n_states, n_actions, dirty = inf.n.shape[0], inf.p.shape[1], inf.dirty
    for i in range(dirty[0]):
        y = dirty[1 + n_states + i]
        dirty[1 + y] = 0
        b = inf.slot[y]
        kept = 0
        for k in range(inf.n[y]):
            empty = True
            for c in range(n_actions):
                empty &= inf.p[b + k, c] == 0.0
            if empty:
                inf.pos[y, inf.o[b + k]] = -1
                continue
            if kept != k:
                inf.p[b + kept] = inf.p[b + k]
                inf.x[b + kept], inf.o[b + kept] = inf.x[b + k], inf.o[b + k]
                inf.pos[y, inf.o[b + kept]] = kept
            kept += 1
        inf.n[y] = kept
    dirty[0] = 0


@nb.njit(cache=True)
def _repack(inf: Influence, p: np.ndarray, x: np.ndarray, o: np.ndarray) -> int:
    """Copy every list into the new heap arrays in state order, keeping each extent's length; the end."""
    end = 0
    for y in range(inf.n.shape[0]):
        if inf.slot[y] < 0:
            continue
        old = inf.slot[y]
        for k in range(inf.n[y]):
            p[end + k] = inf.p[old + k]
            x[end + k], o[end + k] = inf.x[old + k], inf.o[old + k]
        inf.slot[y] = end
        end += inf.cap[y]
    return end


def empty_influence(n: int, width: int, n_actions: int, entries: int = 0) -> Influence:
    """Empty predecessor lists of n states, with a heap of `entries` entries (`grow_influence` adds)."""
    return Influence(
        slot=np.full(n, -1, dtype=np.int64),
        cap=np.zeros(n, dtype=np.int64),
        p=np.zeros((entries, n_actions)),
        x=np.zeros(entries, np.int32),
        o=np.zeros(entries, np.int32),
        pos=np.full((n, width), -1, np.int16),
        n=np.zeros(n, dtype=np.int64),
        used=np.zeros(1, dtype=np.int64),
        dirty=np.zeros(1 + 2 * n, dtype=np.int64),
        need=np.zeros(1 + 2 * n, dtype=np.int64),
    )


def grow_influence(inf: Influence, end: int) -> Influence:
    """The same lists in a heap of at least `end` entries (at least twice what is in use), repacked."""
    live = int(inf.cap.sum())
    size = heap_size(live, end - int(inf.used[0]))
    p, x, o = np.zeros((size, inf.p.shape[1])), np.zeros(size, np.int32), np.zeros(size, np.int32)
    inf.used[0] = _repack(inf, p, x, o)
    return inf._replace(p=p, x=x, o=o)
