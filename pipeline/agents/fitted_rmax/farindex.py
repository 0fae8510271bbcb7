"""Reverse index of the rows' far entries: which (x, a) reference grid state y outside x's stencil.

The planner needs the predecessors of a state whose value changed. Stencil
predecessors are implicit (x = y - o); far ones (wall resets) are listed
here per target y as codes `x * n_actions + a` with the probability, kept up
to date as rows are rebuilt: `remove` (reading the compact rows' far
entries) before a rebuild, `add` (reading the rebuilt dense rows) after.

Few states are far targets (those a wall resets to), and a few of them have
hundreds of far predecessors, so the lists live in a pool of blocks given
only to targets that have any (`FarIndex`); a dense (N, width) table would be
as wide as the most referenced target everywhere (at the `original` preset
83,521 x 256 entries, 0.33 GiB).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numba as nb
import numpy as np

if TYPE_CHECKING:  # compact.py's kernels come first in the kernel cache's order (`__init__.py`)
    from pipeline.agents.fitted_rmax.compact import CompactRows


class FarIndex(NamedTuple):
    """Far predecessors by target y, in a pool of blocks allocated where a target has any."""

    slot: np.ndarray
    """(N,) y's block, -1 while y has never had a far predecessor."""
    code: np.ndarray
    """(B, F) y's far predecessors as `x * A + a`, the first n[y] in use."""
    p: np.ndarray
    """(B, F) their probabilities."""
    n: np.ndarray
    """(N,) far predecessors listed."""
    used: np.ndarray
    """(1,) blocks given out."""


def empty_far_index(n: int) -> FarIndex:
    """No far predecessors for n states, in a pool of no blocks (`grow_far_index` adds)."""
    return FarIndex(
        slot=np.full(n, -1, dtype=np.int64),
        code=np.zeros((0, 4), dtype=np.int64),
        p=np.zeros((0, 4)),
        n=np.zeros(n, dtype=np.int64),
        used=np.zeros(1, dtype=np.int64),
    )


def grow_far_index(index: FarIndex, width: int, blocks: int) -> FarIndex:
    """The same index with blocks `width` entries wide (at least doubling) and room for `blocks` more
    blocks (at least doubling the pool, at most one block per state)."""
    have_blocks, have_width = index.code.shape
    wider = max(width, 2 * have_width) - have_width if width > have_width else 0
    more = 0
    if blocks > have_blocks - int(index.used[0]):
        more = min(max(int(index.used[0]) + blocks, 2 * have_blocks), index.slot.shape[0]) - have_blocks
    pad = ((0, more), (0, wider))
    return index._replace(code=np.pad(index.code, pad), p=np.pad(index.p, pad))


@nb.njit(cache=True)
def remove(xs: np.ndarray, a: int, n_actions: int, rows: CompactRows, index: FarIndex) -> None:
    """Drop the entries of rows (x, a), x in xs, from the index."""
    for x in xs:
        code = x * n_actions + a
        s = rows.row_start[x, a]
        first = rows.row_n[x, a]
        while first > 0 and rows.row_off[s + first - 1] < 0:  # far entries come last, in their order
            first -= 1
        for j in range(first, rows.row_n[x, a]):
            t = rows.row_idx[s + j]
            b = index.slot[t]
            for e in range(index.n[t]):
                if index.code[b, e] == code:
                    last = index.n[t] - 1
                    index.code[b, e] = index.code[b, last]
                    index.p[b, e] = index.p[b, last]
                    index.n[t] = last
                    break


@nb.njit(cache=True)
def add(
    xs: np.ndarray, a: int, n_actions: int, far_idx: np.ndarray, far_p: np.ndarray, index: FarIndex
) -> tuple[int, int]:
    """Add the entries of rows (x, a) (far_idx, far_p: entry i is row xs[i]'s); return (0, 0), or the
    (width, new blocks) the index needs if it is too small.

    Nothing is added when it is short, so the call can be repeated after growing.
    """
    need = index.n.copy()
    for i in range(xs.shape[0]):
        for j in range(far_idx.shape[1]):
            t = far_idx[i, j]
            if t < 0:
                break
            need[t] += 1
    most, new_blocks = 0, 0
    for t in range(need.shape[0]):
        if need[t] > index.n[t]:
            most = max(most, need[t])
            new_blocks += index.slot[t] < 0
    if most > index.code.shape[1] or index.used[0] + new_blocks > index.code.shape[0]:
        return most, new_blocks
    for i in range(xs.shape[0]):
        code = xs[i] * n_actions + a
        for j in range(far_idx.shape[1]):
            t = far_idx[i, j]
            if t < 0:
                break
            if index.slot[t] < 0:
                index.slot[t] = index.used[0]
                index.used[0] += 1
            b = index.slot[t]
            index.code[b, index.n[t]] = code
            index.p[b, index.n[t]] = far_p[i, j]
            index.n[t] += 1
    return 0, 0
