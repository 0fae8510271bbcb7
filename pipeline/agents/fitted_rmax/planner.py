"""Undiscounted planning on the fitted MDP: incremental (prioritized sweeping) and from scratch.

V(x) = max_a Q(x, a), Q(x, a) = V_max for an unknown (x, a), else
`R(x, a) + sum_y P(y | x, a) V(y)` over the row's stencil and far entries
(terminal mass is worth 0).

Rows put most of their mass on x itself, so a backup eliminates the self-loop
exactly: with `c_a` the rest of the sum and `p_a` the self-probability, the
local fixed point is `v'(x) = max_a c_a / (1 - p_a)`; after a backup, x's
own Bellman residual is 0.

Incremental planning keeps V and the sums `C[x, a] = c_a` warm. When V(y)
changes by delta, every predecessor row gets `C[x, a] += P(y | x, a) delta`
(stencil predecessors from their lists, `influence.py`; far ones from the
reverse index, `farindex.py`), and x is queued if its Bellman residual
`|max_a (C[x, a] + p_a V(x)) - V(x)|`, exact and O(|A|), now exceeds the
budget. Rows that changed have their sums recomputed exactly first. When the
queue is empty every Bellman residual is at most the budget.

`mdp` below is a `PlannerModel` (`FittedModel.mdp()`).

Where exits are rare, V converges slowly; the agent then jumps to the exact
value of V's greedy policy (`jumps.py`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.compact import CompactRows
from pipeline.agents.fitted_rmax.farindex import FarIndex
from pipeline.agents.fitted_rmax.influence import Influence


class PlannerModel(NamedTuple):
    """What the planner reads: the rows and the two reverse indexes it propagates changes along."""

    rows: CompactRows
    """R(x, a), P(x | x, a) and the successors other than x, row (x, a) by row."""
    inf: Influence
    """Every state's stencil predecessors."""
    far: FarIndex
    """Every state's far predecessors (codes `x * A + a`)."""


@nb.njit(cache=True)
def _q_parts(x: int, a: int, V: np.ndarray, mdp: PlannerModel) -> tuple[float, float]:
    """(c, p_self) of row (x, a): Q = c + p_self * V(x)."""
    rows = mdp.rows
    row_idx, row_p, row_n = rows.row_idx, rows.row_p, rows.row_n
    c = rows.qrew[x, a]
    s = rows.row_start[x, a]
    for j in range(s, s + row_n[x, a]):
        c += row_p[j] * V[row_idx[j]]
    return c, rows.pself[x, a]


@nb.njit(cache=True)
def local_value(x: int, V: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> tuple[float, int]:
    """The value of x that zeroes its own Bellman residual (self-loops solved exactly), and its argmax.

    The argmax is -1 when the floor binds.
    """
    known = mdp.rows.qknown
    best = floor
    arg = -1
    for a in range(known.shape[1]):
        if not known[x, a]:
            val = v_max
        else:
            c, ps = _q_parts(x, a, V, mdp)
            val = c / (1.0 - ps) if ps < 1.0 - 1e-12 else (floor if c < 0 else v_max)
        if val > best:
            best, arg = val, a
    return best, arg


@nb.njit(cache=True)
def plain_value(x: int, V: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> float:
    """(BV)(x) with the plain Bellman operator."""
    known = mdp.rows.qknown
    best = floor
    for a in range(known.shape[1]):
        if not known[x, a]:
            q = v_max
        else:
            c, ps = _q_parts(x, a, V, mdp)
            q = c + ps * V[x]
        best = max(best, q)
    return best


@nb.njit(cache=True)
def _gap_value(x: int, C: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> float:
    """v'(x) from the warm sums: max_a C[x, a] / (1 - p_a), V_max for unknown actions."""
    pself, known = mdp.rows.pself, mdp.rows.qknown
    best = floor
    for a in range(C.shape[1]):
        if not known[x, a]:
            val = v_max
        else:
            ps = pself[x, a]
            c = C[x, a]
            val = c / (1.0 - ps) if ps < 1.0 - 1e-12 else (floor if c < 0 else v_max)
        best = max(best, val)
    return best


@nb.njit(cache=True)
def _residual_at(
    x: int, V: np.ndarray, C: np.ndarray, mdp: PlannerModel, v_max: float, floor: float
) -> float:
    """|BV(x) - V(x)| from the warm sums: the plain Bellman residual of x."""
    pself, known = mdp.rows.pself, mdp.rows.qknown
    best = floor
    for a in range(C.shape[1]):
        q = C[x, a] + pself[x, a] * V[x] if known[x, a] else v_max
        best = max(best, q)
    return abs(best - V[x])


@nb.njit(cache=True)
def exact_sums(xs: np.ndarray, V: np.ndarray, C: np.ndarray, mdp: PlannerModel) -> None:
    """C[x, a] = R(x, a) + sum over successors other than x of P V, recomputed from the rows."""
    for x in xs:
        for a in range(C.shape[1]):
            C[x, a] = _q_parts(x, a, V, mdp)[0]


@nb.njit(cache=True)
def _push(queue: np.ndarray, tail: int, x: int) -> int:
    queue[tail] = x
    return (tail + 1) % queue.shape[0]


@nb.njit(cache=True)
def plan_worklist(
    V: np.ndarray,
    C: np.ndarray,
    seeds: np.ndarray,
    mdp: PlannerModel,
    v_max: float,
    floor: float,
    theta: float,
    max_backups: int,
    hot: float = 1.0,
    scan_all: bool = True,
) -> int:
    """Plan from the warm V and C until every Bellman residual is <= theta; return state-action backups.

    `seeds` are the states whose rows changed (sorted, unique). With `scan_all`, every state's gap
    is checked first (O(|X| |A|)), so what a capped call or a jump left behind is found. Without, only
    the seeds are: right when the last call converged and nothing but the seeds' rows changed since,
    for then no other state's residual can exceed theta, and the queue starts in the same order as
    with the full scan. Two FIFO queues: gaps >= `hot` first, a queued state is never moved (cheap,
    roughly prioritized).
    """
    inf_p, inf_x, inf_n, inf_slot = mdp.inf.p, mdp.inf.x, mdp.inf.n, mdp.inf.slot
    rev_code, rev_p, rev_n, rev_slot = mdp.far.code, mdp.far.p, mdp.far.n, mdp.far.slot
    n_actions = C.shape[1]
    n = V.shape[0]
    queues = np.empty((2, n + 1), dtype=np.int64)
    heads = np.zeros(2, dtype=np.int64)
    tails = np.zeros(2, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    exact_sums(seeds, V, C, mdp)
    for i in range(n if scan_all else seeds.shape[0]):
        x = i if scan_all else seeds[i]
        gap = _residual_at(x, V, C, mdp, v_max, floor)
        if gap > theta:
            q = 0 if gap >= hot else 1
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
        new = _gap_value(x, C, mdp, v_max, floor)
        backups += n_actions
        change = new - V[x]
        V[x] = new
        if change == 0.0:
            continue
        m, b, r = inf_n[x], inf_slot[x], rev_slot[x]
        for e in range(m + rev_n[x]):
            if e < m:
                xp = inf_x[b + e]
                for a in range(n_actions):
                    C[xp, a] += inf_p[b + e, a] * change
            else:
                code = rev_code[r, e - m]
                xp = code // n_actions
                C[xp, code % n_actions] += rev_p[r, e - m] * change
            if not inq[xp]:
                gap = _residual_at(xp, V, C, mdp, v_max, floor)
                if gap > theta:
                    q = 0 if gap >= hot else 1
                    tails[q] = _push(queues[q], tails[q], xp)
                    inq[xp] = True
    return backups


@nb.njit(cache=True)
def bellman_residual(V: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> float:
    """max_x |BV(x) - V(x)| with the plain Bellman operator (no self-loop elimination)."""
    worst = 0.0
    for x in range(V.shape[0]):
        worst = max(worst, abs(plain_value(x, V, mdp, v_max, floor) - V[x]))
    return worst


@nb.njit(cache=True)
def value_iteration(
    V: np.ndarray,
    mdp: PlannerModel,
    v_max: float,
    floor: float,
    theta: float,
    max_sweeps: int,
) -> int:
    """Plain Gauss-Seidel sweeps over every state until the Bellman residual is <= theta; return sweeps."""
    for sweep in range(max_sweeps):
        for x in range(V.shape[0]):
            V[x] = plain_value(x, V, mdp, v_max, floor)
        if bellman_residual(V, mdp, v_max, floor) <= theta:
            return sweep + 1
    return max_sweeps
