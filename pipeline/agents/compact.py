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
contiguous block instead of the whole dense stencil: on 47 planning calls
captured from an `mc3d` transfer run, 7.7 ms per call instead of 12.4, the
same values to the bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.rows import RowArrays


class CompactRows(NamedTuple):
    """Every action's rows laid out by state, so that a backup of x reads one contiguous block."""

    row_idx: np.ndarray
    """(N, A, W) successors other than x (stencil, then far entries)."""
    row_p: np.ndarray
    """(N, A, W) their probabilities."""
    row_off: np.ndarray
    """(N, A, W) stencil offset of an entry, -1 for far entries."""
    row_n: np.ndarray
    """(N, A) entries in use."""
    pself: np.ndarray
    """(N, A) P(x | x, a)."""
    qrew: np.ndarray
    """(N, A) R(x, a)."""
    qknown: np.ndarray
    """(N, A) bool: (x, a) is known."""


@nb.njit(cache=True)
def compact_rows(
    a: int, xs: np.ndarray, dense: RowArrays, nbr: np.ndarray, center: int, rows: CompactRows
) -> int:
    """Write the compact rows (x, a), x in xs, from action a's `dense` rows; 0, or the width needed."""
    P, far_idx, far_p = dense.P, dense.far_idx, dense.far_p
    row_idx, row_p, row_off, row_n = rows.row_idx, rows.row_p, rows.row_off, rows.row_n
    width = row_idx.shape[2]
    most = 0
    for x in xs:
        n = 0
        for o in range(P.shape[1]):
            if o != center and P[x, o] != 0.0:
                n += 1
        for j in range(far_idx.shape[1]):
            if far_idx[x, j] < 0:
                break
            n += 1
        most = max(most, n)
    if most > width:
        return most
    for x in xs:
        n = 0
        for o in range(P.shape[1]):
            if o != center and P[x, o] != 0.0:
                row_idx[x, a, n] = nbr[x, o]
                row_p[x, a, n] = P[x, o]
                row_off[x, a, n] = o
                n += 1
        for j in range(far_idx.shape[1]):
            if far_idx[x, j] < 0:
                break
            row_idx[x, a, n] = far_idx[x, j]
            row_p[x, a, n] = far_p[x, j]
            row_off[x, a, n] = -1
            n += 1
        row_n[x, a] = n
        rows.pself[x, a] = P[x, center]
        rows.qrew[x, a] = dense.rew[x]
        rows.qknown[x, a] = dense.known[x]
    return 0


@nb.njit(cache=True)
def update_influence(
    xs, a, row_idx, row_p, row_off, row_n, inf_p, inf_x, inf_o, inf_n, inf_pos, dirty, clear
) -> None:
    """Write (or, with `clear`, zero) P(y | x, a) in y's predecessor list for the stencil entries of (x, a).

    Called with `clear` on the old compact rows before they are rewritten, then on the new ones, so
    only the entries that were or become non-zero are touched. `inf_pos[y, o]` is the slot of offset
    o in y's list (-1: none). A new predecessor is inserted in offset order; clearing only zeroes, and
    appends y to `dirty` (`dirty[0]` counts, `dirty[1 + y]` flags) for `prune_influence`.
    """
    n_states = inf_n.shape[0]
    for x in xs:
        for j in range(row_n[x, a]):
            o = row_off[x, a, j]
            if o < 0:
                continue
            y = row_idx[x, a, j]
            k = inf_pos[y, o]
            if clear:
                if k >= 0:
                    inf_p[y, k, a] = 0.0
                    if not dirty[1 + y]:
                        dirty[1 + y] = 1
                        dirty[1 + n_states + dirty[0]] = y
                        dirty[0] += 1
                continue
            if k < 0:
                n = inf_n[y]
                k = n
                while k > 0 and inf_o[y, k - 1] > o:
                    inf_p[y, k] = inf_p[y, k - 1]
                    inf_x[y, k], inf_o[y, k] = inf_x[y, k - 1], inf_o[y, k - 1]
                    inf_pos[y, inf_o[y, k]] = k
                    k -= 1
                inf_p[y, k] = 0.0
                inf_x[y, k], inf_o[y, k] = x, o
                inf_pos[y, o] = k
                inf_n[y] = n + 1
            inf_p[y, k, a] = row_p[x, a, j]


@nb.njit(cache=True)
def prune_influence(inf_p, inf_x, inf_o, inf_n, inf_pos, dirty) -> None:
    """Drop the predecessors whose every action went to zero from the lists of the `dirty` states."""
    n_states, n_actions = inf_n.shape[0], inf_p.shape[2]
    for i in range(dirty[0]):
        y = dirty[1 + n_states + i]
        dirty[1 + y] = 0
        kept = 0
        for k in range(inf_n[y]):
            empty = True
            for b in range(n_actions):
                empty &= inf_p[y, k, b] == 0.0
            if empty:
                inf_pos[y, inf_o[y, k]] = -1
                continue
            if kept != k:
                inf_p[y, kept] = inf_p[y, k]
                inf_x[y, kept], inf_o[y, kept] = inf_x[y, k], inf_o[y, k]
                inf_pos[y, inf_o[y, kept]] = kept
            kept += 1
        inf_n[y] = kept
    dirty[0] = 0


def empty_influence(n: int, width: int, n_actions: int) -> tuple[np.ndarray, ...]:
    """Empty predecessor lists (inf_p, inf_x, inf_o, inf_n, inf_pos) and the `dirty` buffer."""
    return (
        np.zeros((n, width, n_actions)), np.zeros((n, width), dtype=np.int32),
        np.zeros((n, width), dtype=np.int32), np.zeros(n, dtype=np.int64),
        np.full((n, width), -1, dtype=np.int16), np.zeros(1 + 2 * n, dtype=np.int64),
    )  # fmt: skip
