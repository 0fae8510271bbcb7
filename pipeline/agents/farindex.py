"""Reverse index of the rows' far entries: which (x, a) reference grid state y outside x's stencil.

The planner needs the predecessors of a state whose value changed. Stencil
predecessors are implicit (x = y - o); far ones (wall resets) are listed
here per target y as codes `x * n_actions + a` with the probability, kept up
to date as rows are rebuilt: `remove` (reading the compact rows' far
entries) before a rebuild, `add` (reading the rebuilt dense rows) after.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def remove(xs: np.ndarray, a: int, n_actions: int, rows, rev_code, rev_p, rev_n) -> None:
    """Drop the entries of rows (x, a), x in xs, from the index (rows: `compact.CompactRows`)."""
    for x in xs:
        code = x * n_actions + a
        s = rows.row_slot[x]
        first = rows.row_n[x, a]
        while first > 0 and rows.row_off[s, a, first - 1] < 0:  # far entries come last, in their order
            first -= 1
        for j in range(first, rows.row_n[x, a]):
            t = rows.row_idx[s, a, j]
            for e in range(rev_n[t]):
                if rev_code[t, e] == code:
                    last = rev_n[t] - 1
                    rev_code[t, e] = rev_code[t, last]
                    rev_p[t, e] = rev_p[t, last]
                    rev_n[t] = last
                    break


@nb.njit(cache=True)
def add(xs: np.ndarray, a: int, n_actions: int, far_idx, far_p, rev_code, rev_p, rev_n) -> int:
    """Add the entries of rows (x, a) (far_idx, far_p: entry i is row xs[i]'s); return 0, or the
    capacity needed if the index is too small.

    Nothing is added when the capacity is short, so the call can be repeated after growing.
    """
    need = rev_n.copy()
    for i in range(xs.shape[0]):
        for j in range(far_idx.shape[1]):
            t = far_idx[i, j]
            if t < 0:
                break
            need[t] += 1
    most = need.max() if need.shape[0] else 0
    if most > rev_code.shape[1]:
        return most
    for i in range(xs.shape[0]):
        code = xs[i] * n_actions + a
        for j in range(far_idx.shape[1]):
            t = far_idx[i, j]
            if t < 0:
                break
            rev_code[t, rev_n[t]] = code
            rev_p[t, rev_n[t]] = far_p[i, j]
            rev_n[t] += 1
    return 0
