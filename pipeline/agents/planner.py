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
(stencil predecessors from the lists `inf_*`, `compact.py`; far ones from the
reverse index, `farindex.py`), and x is queued if its Bellman residual
`|max_a (C[x, a] + p_a V(x)) - V(x)|`, exact and O(|A|), now exceeds the
budget. Rows that changed have their sums recomputed exactly first. When the
queue is empty every Bellman residual is at most the budget.

`mdp` below is a `PlannerModel` (`FittedModel.mdp()`).

Where exits are rare, V converges slowly: undiscounted, a region that leaves
with probability p per step is worth about -1/p, and plain backups approach
that at rate 1 - p (docs/performance.md has a TIMBREL trial's case). The agent then
jumps (`plan_with_jumps`): `policy_system` gives the linear system of
the greedy policy of V, whose exact solution (a sparse solve) replaces V, and
the worklist goes on from there: modified policy iteration, the same fixed
point and the same residual test. A policy that loops with no exit at some
states would make that system singular; there it quits at the floor instead
(`no_exit_states`), which is what the floored values are.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np


class PlannerModel(NamedTuple):
    """The arrays the planner reads, named as `FittedModel` names them."""

    row_slot: np.ndarray
    """(N,) x's block of `row_idx` and `row_p` (-1: every row of x is empty)."""
    row_idx: np.ndarray
    """(M, A, W) successors of row (x, a) other than x: stencil and far entries."""
    row_p: np.ndarray
    """(M, A, W) their probabilities."""
    row_n: np.ndarray
    """(N, A) entries in use."""
    pself: np.ndarray
    """(N, A) P(x | x, a), the self-loop the backup solves exactly."""
    qrew: np.ndarray
    """(N, A) R(x, a)."""
    qknown: np.ndarray
    """(N, A) bool: (x, a) is known (else worth V_max)."""
    inf_slot: np.ndarray
    """(N,) y's block of `inf_p` and `inf_x` (-1: y has no stencil predecessor)."""
    inf_p: np.ndarray
    """(M, W3, A) P(y | x, a) of y's stencil predecessors x (`compact.Influence`)."""
    inf_x: np.ndarray
    """(M, W3) those predecessors."""
    inf_n: np.ndarray
    """(N,) predecessors listed."""
    rev_code: np.ndarray
    """(N, F) far predecessors of y as `x * A + a` (`farindex.py`); `rev_p`: their probabilities."""
    rev_p: np.ndarray
    rev_n: np.ndarray
    """(N,) far predecessors listed."""


@nb.njit(cache=True)
def _q_parts(x: int, a: int, V: np.ndarray, mdp: PlannerModel) -> tuple[float, float]:
    """(c, p_self) of row (x, a): Q = c + p_self * V(x)."""
    row_idx, row_p, row_n = mdp.row_idx, mdp.row_p, mdp.row_n
    c = mdp.qrew[x, a]
    s = mdp.row_slot[x]
    for j in range(row_n[x, a]):
        c += row_p[s, a, j] * V[row_idx[s, a, j]]
    return c, mdp.pself[x, a]


@nb.njit(cache=True)
def local_value(x: int, V: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> tuple[float, int]:
    """The value of x that zeroes its own Bellman residual (self-loops solved exactly), and its argmax.

    The argmax is -1 when the floor binds.
    """
    known = mdp.qknown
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
    known = mdp.qknown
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
    pself, known = mdp.pself, mdp.qknown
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
    pself, known = mdp.pself, mdp.qknown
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
    inf_p, inf_x, inf_n = mdp.inf_p, mdp.inf_x, mdp.inf_n
    rev_code, rev_p, rev_n = mdp.rev_code, mdp.rev_p, mdp.rev_n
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
        m, b = inf_n[x], mdp.inf_slot[x]
        for e in range(m + rev_n[x]):
            if e < m:
                xp = inf_x[b, e]
                for a in range(n_actions):
                    C[xp, a] += inf_p[b, e, a] * change
            else:
                code = rev_code[x, e - m]
                xp = code // n_actions
                C[xp, code % n_actions] += rev_p[x, e - m] * change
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


@nb.njit(cache=True)
def no_exit_states(mdp: PlannerModel, policy: np.ndarray, exit_mass: float = 1e-9) -> np.ndarray:
    """States from which the allowed actions can never reach an exit: a closed loop with no way out.

    `policy[x]` is the one action allowed at x, -1 for "x is an exit itself" (it quits), or -2 for
    every action. An exit is an unknown action (worth V_max) or a row with terminal mass. Backward
    breadth-first search from the exits over the reverse indexes `plan_worklist` propagates along.
    """
    row_p, row_n, pself, known = mdp.row_p, mdp.row_n, mdp.pself, mdp.qknown
    inf_p, inf_x, inf_n, rev_code, rev_n = mdp.inf_p, mdp.inf_x, mdp.inf_n, mdp.rev_code, mdp.rev_n
    n, n_actions = known.shape
    reach = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for x in range(n):
        reach[x] = policy[x] == -1
        for a in range(n_actions):
            if policy[x] == -2 or policy[x] == a:
                mass = pself[x, a]
                for j in range(row_n[x, a]):
                    mass += row_p[mdp.row_slot[x], a, j]
                if not known[x, a] or 1.0 - mass > exit_mass:
                    reach[x] = True
        if reach[x]:
            queue[tail] = x
            tail += 1
    head = 0
    while head < tail:
        y = queue[head]
        head += 1
        m, b = inf_n[y], mdp.inf_slot[y]
        for e in range(m + rev_n[y]):
            if e < m:
                x = inf_x[b, e]
                allowed = policy[x] == -2 or (policy[x] >= 0 and inf_p[b, e, policy[x]] > 0.0)
            else:
                code = rev_code[y, e - m]
                x = code // n_actions
                allowed = policy[x] == -2 or policy[x] == code % n_actions
            if allowed and not reach[x]:
                reach[x] = True
                queue[tail] = x
                tail += 1
    return ~reach


@nb.njit(cache=True)
def greedy_policy(V: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> np.ndarray:
    """argmax_a of the local values at every state (-1 where the floor binds: the state quits)."""
    policy = np.empty(V.shape[0], dtype=np.int64)
    for x in range(V.shape[0]):
        policy[x] = local_value(x, V, mdp, v_max, floor)[1]
    return policy


@nb.njit(cache=True)
def policy_system(
    policy: np.ndarray, mdp: PlannerModel, v_max: float, floor: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(I - P_pi) V = R_pi for `policy` as COO triplets (rows, cols, values) and the right-hand side.

    A quitting state (-1) is worth the floor and a state whose action is unknown V_max: identity rows.
    The caller makes the policy proper first (states of a closed loop quit), so the system is regular.
    """
    row_idx, row_p, row_n, pself = mdp.row_idx, mdp.row_p, mdp.row_n, mdp.pself
    rew, known = mdp.qrew, mdp.qknown
    n = policy.shape[0]
    size = n
    for x in range(n):
        a = policy[x]
        if a >= 0 and known[x, a]:
            size += row_n[x, a]
    rows = np.empty(size, dtype=np.int64)
    cols = np.empty(size, dtype=np.int64)
    vals = np.empty(size)
    rhs = np.empty(n)
    k = 0
    for x in range(n):
        a = policy[x]
        rows[k], cols[k] = x, x
        if a < 0 or not known[x, a]:
            vals[k], rhs[x] = 1.0, floor if a < 0 else v_max
            k += 1
            continue
        vals[k], rhs[x] = 1.0 - pself[x, a], rew[x, a]
        k += 1
        s = mdp.row_slot[x]
        for j in range(row_n[x, a]):
            rows[k], cols[k], vals[k] = x, row_idx[s, a, j], -row_p[s, a, j]
            k += 1
    return rows, cols, vals, rhs


def plan_with_jumps(
    V: np.ndarray,
    C: np.ndarray,
    seeds: np.ndarray,
    mdp: PlannerModel,
    v_max: float,
    floor: float,
    theta: float,
    max_backups: int,
    jump_backups: int,
    scan_all: bool = True,
) -> tuple[int, int]:
    """`plan_worklist` in slices of `jump_backups`; after a slice that did not converge, jump to the
    exact value of the greedy policy. Returns (state-action backups, jumps); the call converged iff
    backups < max_backups. `scan_all=False` is for a call after one that converged (see
    `plan_worklist`); every slice after the first scans all states."""
    backups = jumps = 0
    while True:
        budget = min(max(1, jump_backups), max_backups - backups)
        done = plan_worklist(V, C, seeds, mdp, v_max, floor, theta, budget, 1.0, scan_all)
        scan_all = True
        backups += done
        if done < budget or backups >= max_backups:
            return backups, jumps
        jump_to_policy_value(V, C, mdp, v_max, floor)
        jumps += 1
        seeds = np.zeros(0, dtype=np.int64)


def jump_to_policy_value(V: np.ndarray, C: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> None:
    """V <- the exact value of V's greedy policy, made proper (closed loops quit at the floor), floored;
    the warm sums C are recomputed."""
    import scipy.sparse  # here: half a second of import that only a jump needs
    import scipy.sparse.linalg

    policy = greedy_policy(V, mdp, v_max, floor)
    policy[no_exit_states(mdp, policy)] = -1
    rows, cols, vals, rhs = policy_system(policy, mdp, v_max, floor)
    n = V.shape[0]
    system = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))
    # BiCGSTAB from the current V: far cheaper on mc3d than a direct solve (docs/performance.md).
    value, info = scipy.sparse.linalg.bicgstab(system, rhs, x0=V.copy(), rtol=1e-12, maxiter=2000)
    if info != 0 or not np.all(np.isfinite(value)):
        value = scipy.sparse.linalg.spsolve(system.tocsc(), rhs)
    V[:] = np.clip(value, floor, v_max)
    exact_sums(np.arange(n), V, C, mdp)
