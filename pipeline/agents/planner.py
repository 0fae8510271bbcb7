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
predecessor x by at most `max_a P(y | x, a) * |delta|` if V(y) rose, and by at
most `P(y | x, g) * |delta|` if it fell, g being x's greedy action when x was
last backed up (BV(x) >= Q(x, g), which fell by exactly that). Values mostly
fall (optimism gives way to data) and a state whose greedy action is still
optimistic hears nothing of falls. Stencil predecessors x = y - o are read
from `rinfl` (`compact.py`), far ones from the reverse index `rev`
(`farindex.py`). States whose bound exceeds the
residual budget are queued; rows that changed get an infinite bound. When the
queue is empty every bound, hence every Bellman residual, is at most the
budget.

`mdp` below is the tuple `(nbr, row_idx, row_p, row_n, pself, rew, known,
rinfl, rev_code, rev_p, rev_n)` built by `FittedModel.mdp()` (`compact.py`).
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _q_parts(x: int, a: int, V: np.ndarray, mdp: tuple, center: int) -> tuple[float, float]:
    """(c, p_self) of row (x, a): Q = c + p_self * V(x)."""
    row_idx, row_p, row_n, pself, rew = mdp[1], mdp[2], mdp[3], mdp[4], mdp[5]
    c = rew[x, a]
    for j in range(row_n[x, a]):
        c += row_p[x, a, j] * V[row_idx[x, a, j]]
    return c, pself[x, a]


@nb.njit(cache=True)
def local_value(
    x: int, V: np.ndarray, mdp: tuple, center: int, v_max: float, floor: float
) -> tuple[float, int]:
    """The value of x that zeroes its own Bellman residual (self-loops solved exactly), and its argmax.

    The argmax is -1 when the floor binds.
    """
    known = mdp[6]
    best = floor
    arg = -1
    for a in range(known.shape[1]):
        if not known[x, a]:
            val = v_max
        else:
            c, ps = _q_parts(x, a, V, mdp, center)
            val = c / (1.0 - ps) if ps < 1.0 - 1e-12 else (floor if c < 0 else v_max)
        if val > best:
            best, arg = val, a
    return best, arg


@nb.njit(cache=True)
def plain_value(x: int, V: np.ndarray, mdp: tuple, center: int, v_max: float, floor: float) -> float:
    """(BV)(x) with the plain Bellman operator."""
    known = mdp[6]
    best = floor
    for a in range(known.shape[1]):
        if not known[x, a]:
            q = v_max
        else:
            c, ps = _q_parts(x, a, V, mdp, center)
            q = c + ps * V[x]
        best = max(best, q)
    return best


@nb.njit(cache=True)
def _push(queue: np.ndarray, tail: int, x: int) -> int:
    queue[tail] = x
    return (tail + 1) % queue.shape[0]


@nb.njit(cache=True)
def plan_worklist(
    V: np.ndarray,
    pending: np.ndarray,
    greedy: np.ndarray,
    seeds: np.ndarray,
    mdp: tuple,
    center: int,
    v_max: float,
    floor: float,
    theta: float,
    max_backups: int,
    hot: float = 1.0,
) -> int:
    """Plan from the warm V until every residual bound is <= theta; return state-action backups done.

    Two FIFO queues: states whose bound reaches `hot` (always: changed rows, bound infinite) go
    first, the others after; a queued state is never moved. On mc3d (steps 500-1000, seed 0)
    this did 13.9k backups per step at 240 ns each, a max-heap 11.2k at 430 ns, one FIFO 17.1k.
    """
    nbr, rinfl, rev_code, rev_p, rev_n = mdp[0], mdp[7], mdp[8], mdp[9], mdp[10]
    n_actions = mdp[6].shape[1]
    n = V.shape[0]
    width = nbr.shape[1]
    queues = np.empty((2, n + 1), dtype=np.int64)
    heads = np.zeros(2, dtype=np.int64)
    tails = np.zeros(2, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    for x in seeds:
        pending[x] = np.inf
    for x in range(n):  # the seeds, and bounds left over from a capped call
        if pending[x] > theta:
            q = 0 if pending[x] >= hot else 1
            tails[q] = _push(queues[q], tails[q], x)
            inq[x] = True
    backups = 0
    while backups < max_backups:
        q = 0 if heads[0] != tails[0] else 1
        if heads[q] == tails[q]:
            break
        x = queues[q, heads[q]]
        heads[q] = (heads[q] + 1) % (n + 1)
        inq[x] = False
        new, greedy[x] = local_value(x, V, mdp, center, v_max, floor)
        backups += n_actions
        change = abs(new - V[x])
        fell = new < V[x]
        V[x] = new
        pending[x] = 0.0
        if change == 0.0:
            continue
        for e in range(width + rev_n[x]):
            if e < width:
                if rinfl[x, e, n_actions] == 0.0:
                    continue
                xp = nbr[x, width - 1 - e]
                if fell:
                    g = greedy[xp]
                    if g < 0 or rinfl[x, e, g] == 0.0:
                        continue
                    pending[xp] += rinfl[x, e, g] * change
                else:
                    pending[xp] += rinfl[x, e, n_actions] * change
            else:
                code = rev_code[x, e - width]
                xp = code // n_actions
                if fell and code % n_actions != greedy[xp]:
                    continue
                pending[xp] += rev_p[x, e - width] * change
            if pending[xp] > theta and not inq[xp]:
                q = 0 if pending[xp] >= hot else 1
                tails[q] = _push(queues[q], tails[q], xp)
                inq[xp] = True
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
