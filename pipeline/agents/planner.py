"""Undiscounted planning on the fitted MDP, incremental (a worklist) and from scratch (the reference).

V(x) = max_a Q(x, a), Q(x, a) = V_max for an unknown (x, a), else
`R(x, a) + sum_y P(y | x, a) V(y)` over the row's stencil and far entries
(terminal mass is worth 0).

Rows put most of their mass on x itself, so a backup eliminates the self-loop
exactly: with `c_a` the rest of the sum and `p_a` the self-probability, the
local fixed point is `V(x) = max_a c_a / (1 - p_a)`; after a backup x's own
Bellman residual is 0.

Incremental planning keeps V warm and an upper bound `pending[x]` on x's
Bellman residual. A change of V(y) by delta raises the bound of every
predecessor x by at most `P(y | x, a) * |delta|`: for stencil predecessors
x = y - o the planner uses `infl[x, o] = max_a P(x + o | x, a)`, for far ones
the reverse index `rev` (see `farindex.py`). States whose bound exceeds the
residual budget are queued; rows that changed get an infinite bound. When the
queue is empty every bound, hence every Bellman residual, is at most the
budget.

`mdp` below is the tuple `(nbr, P, far_idx, far_p, rew, known, infl,
rev_code, rev_p, rev_n)` built by `FittedModel.mdp()`.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _q_parts(x: int, a: int, V: np.ndarray, mdp: tuple, center: int) -> tuple[float, float]:
    """(c, p_self) of row (x, a): Q = c + p_self * V(x)."""
    nbr, P, far_idx, far_p, rew = mdp[0], mdp[1], mdp[2], mdp[3], mdp[4]
    c = rew[a, x]
    for o in range(nbr.shape[1]):
        p = P[a, x, o]
        if o != center and p != 0.0:
            c += p * V[nbr[x, o]]
    for j in range(far_idx.shape[2]):
        t = far_idx[a, x, j]
        if t < 0:
            break
        c += far_p[a, x, j] * V[t]
    return c, P[a, x, center]


@nb.njit(cache=True)
def local_value(x: int, V: np.ndarray, mdp: tuple, center: int, v_max: float, floor: float) -> float:
    """The value of x that zeroes its own Bellman residual (self-loops solved exactly)."""
    known = mdp[5]
    best = floor
    for a in range(known.shape[0]):
        if not known[a, x]:
            val = v_max
        else:
            c, ps = _q_parts(x, a, V, mdp, center)
            val = c / (1.0 - ps) if ps < 1.0 - 1e-12 else (floor if c < 0 else v_max)
        best = max(best, val)
    return best


@nb.njit(cache=True)
def plain_value(x: int, V: np.ndarray, mdp: tuple, center: int, v_max: float, floor: float) -> float:
    """(BV)(x) with the plain Bellman operator."""
    known = mdp[5]
    best = floor
    for a in range(known.shape[0]):
        if not known[a, x]:
            q = v_max
        else:
            c, ps = _q_parts(x, a, V, mdp, center)
            q = c + ps * V[x]
        best = max(best, q)
    return best


@nb.njit(cache=True)
def plan_worklist(
    V: np.ndarray,
    pending: np.ndarray,
    seeds: np.ndarray,
    mdp: tuple,
    center: int,
    v_max: float,
    floor: float,
    theta: float,
    max_backups: int,
) -> int:
    """Plan from the warm V until every residual bound is <= theta; return state-action backups done."""
    nbr, infl, rev_code, rev_p, rev_n = mdp[0], mdp[6], mdp[7], mdp[8], mdp[9]
    n_actions = mdp[5].shape[0]
    n = V.shape[0]
    width = nbr.shape[1]
    queue = np.empty(n + 1, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    head, tail, size = 0, 0, 0
    for x in seeds:
        pending[x] = np.inf
    for x in range(n):  # the seeds, and bounds left over from a capped call
        if pending[x] > theta:
            inq[x] = True
            queue[tail] = x
            tail += 1
            size += 1
    backups = 0
    while size > 0 and backups < max_backups:
        x = queue[head]
        head = (head + 1) % (n + 1)
        size -= 1
        inq[x] = False
        new = local_value(x, V, mdp, center, v_max, floor)
        backups += n_actions
        change = abs(new - V[x])
        V[x] = new
        pending[x] = 0.0
        if change == 0.0:
            continue
        for e in range(width + rev_n[x]):
            if e < width:
                if e == center or nbr[x, width - 1 - e] < 0:
                    continue
                xp = nbr[x, width - 1 - e]
                pending[xp] += infl[xp, e] * change
            else:
                xp = rev_code[x, e - width] // n_actions
                pending[xp] += rev_p[x, e - width] * change
            if pending[xp] > theta and not inq[xp]:
                inq[xp] = True
                queue[tail] = xp
                tail = (tail + 1) % (n + 1)
                size += 1
    return backups


@nb.njit(cache=True)
def bellman_residual(V: np.ndarray, mdp: tuple, center: int, v_max: float, floor: float) -> float:
    """max_x |BV(x) - V(x)| with the plain Bellman operator (no self-loop elimination)."""
    worst = 0.0
    for x in range(V.shape[0]):
        worst = max(worst, abs(plain_value(x, V, mdp, center, v_max, floor) - V[x]))
    return worst


@nb.njit(cache=True)
def value_iteration(
    V: np.ndarray,
    mdp: tuple,
    center: int,
    v_max: float,
    floor: float,
    theta: float,
    max_sweeps: int,
) -> int:
    """Plain Gauss-Seidel sweeps over every state until the Bellman residual is <= theta; return sweeps."""
    for sweep in range(max_sweeps):
        for x in range(V.shape[0]):
            V[x] = plain_value(x, V, mdp, center, v_max, floor)
        if bellman_residual(V, mdp, center, v_max, floor) <= theta:
            return sweep + 1
    return max_sweeps
