"""Compact rows for the planner, and the reverse stencil influence.

`rows.build_rows` fills a dense 3^k stencil per row; most of it is zero (a
row of `mc3d` has about 21 non-zero entries of 81). The planner reads compact
lists instead: per (a, x) the successors other than x itself (stencil and
far entries together), their probabilities, and the self-probability apart,
so that a backup can solve the self-loop exactly.

`rinfl[y, o, a] = P(y | x, a)` for the predecessor `x = y - o`, and
`rinfl[y, o, A] = max_a P(y | x, a)`: read contiguously when V(y) changes.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True)
def compact_rows(a, xs, P, far_idx, far_p, rew, known, nbr, center, rows) -> int:
    """Write the compact lists of rows (x, a), x in xs (P etc.: action a's); 0, or the width needed.

    `rows` = (row_idx, row_p, row_off (N, A, W), row_n, pself, qrew, qknown (N, A)), laid out by
    state so that a backup of x reads one contiguous block; `row_off` is the stencil offset of an
    entry, -1 for far entries.
    """
    row_idx, row_p, row_off, row_n, pself, qrew, qknown = rows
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
        pself[x, a] = P[x, center]
        qrew[x, a] = rew[x]
        qknown[x, a] = known[x]
    return 0


@nb.njit(cache=True)
def update_influence(xs, a, row_idx, row_p, row_off, row_n, rinfl, clear) -> None:
    """Write (or, with `clear`, zero) rinfl[y, o, a] for the stencil entries of rows (x, a), and the max.

    Called with `clear` on the old compact rows before they are rewritten, then on the new ones, so
    only the entries that were or become non-zero are touched.
    """
    n_actions = rinfl.shape[2] - 1
    for x in xs:
        for j in range(row_n[x, a]):
            o = row_off[x, a, j]
            if o < 0:
                continue
            y = row_idx[x, a, j]
            rinfl[y, o, a] = 0.0 if clear else row_p[x, a, j]
            m = 0.0
            for b in range(n_actions):
                m = max(m, rinfl[y, o, b])
            rinfl[y, o, n_actions] = m
