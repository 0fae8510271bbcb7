"""Policy jumps: planning calls that jump to the exact value of the greedy policy where backups crawl.

Where exits are rare, V converges slowly: undiscounted, a region that leaves
with probability p per step is worth about -1/p, and plain backups approach
that at rate 1 - p (docs/performance.md has a TIMBREL trial's case). The agent then
jumps (`plan_with_jumps`): `policy_system` gives the linear system of
the greedy policy of V, whose exact solution (a sparse solve) replaces V, and
the worklist (`planner.plan_worklist`) goes on from there: modified policy
iteration, the same fixed point and the same residual test. A policy that
loops with no exit at some states would make that system singular; there it
quits at the floor instead (`no_exit_states`), which is what the floored
values are.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.compact import CompactRows
from pipeline.agents.fitted_rmax.farindex import FarIndex
from pipeline.agents.fitted_rmax.influence import Influence
from pipeline.agents.fitted_rmax.planner import PlannerModel, exact_sums, local_value, plan_worklist


@nb.njit(cache=True)
def no_exit_states(mdp: PlannerModel, policy: np.ndarray, exit_mass: float = 1e-9) -> np.ndarray:
    """States from which the allowed actions can never reach an exit: a closed loop with no way out.

    `policy[x]` is the one action allowed at x, -1 for "x is an exit itself" (it quits), or -2 for
    every action. An exit is an unknown action (worth V_max) or a row with terminal mass. Backward
    breadth-first search from the exits over the reverse indexes `plan_worklist` propagates along.
    """
    rows, inf, far = mdp.rows, mdp.inf, mdp.far
    row_p, row_n, pself, known = rows.row_p, rows.row_n, rows.pself, rows.qknown
    inf_p, inf_x, inf_n, rev_code, rev_n = inf.p, inf.x, inf.n, far.code, far.n
    n, n_actions = known.shape
    reach = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for x in range(n):
        reach[x] = policy[x] == -1
        for a in range(n_actions):
            if policy[x] == -2 or policy[x] == a:
                mass = pself[x, a]
                s = rows.row_start[x, a]
                for j in range(s, s + row_n[x, a]):
                    mass += row_p[j]
                if not known[x, a] or 1.0 - mass > exit_mass:
                    reach[x] = True
        if reach[x]:
            queue[tail] = x
            tail += 1
    head = 0
    while head < tail:
        y = queue[head]
        head += 1
        m, b, r = inf_n[y], inf.slot[y], far.slot[y]
        for e in range(m + rev_n[y]):
            if e < m:
                x = inf_x[b + e]
                allowed = policy[x] == -2 or (policy[x] >= 0 and inf_p[b + e, policy[x]] > 0.0)
            else:
                code = rev_code[r, e - m]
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


class PolicySystem(NamedTuple):
    """(I - P_pi) V = R_pi as COO triplets and the right-hand side."""

    rows: np.ndarray
    """(M,) the row of each entry."""
    cols: np.ndarray
    """(M,) its column."""
    vals: np.ndarray
    """(M,) its value."""
    rhs: np.ndarray
    """(N,) R_pi."""


@nb.njit(cache=True)
def policy_system(policy: np.ndarray, mdp: PlannerModel, v_max: float, floor: float) -> PolicySystem:
    """(I - P_pi) V = R_pi for `policy`.

    A quitting state (-1) is worth the floor and a state whose action is unknown V_max: identity rows.
    The caller makes the policy proper first (states of a closed loop quit), so the system is regular.
    """
    rows = mdp.rows
    row_idx, row_p, row_n, pself = rows.row_idx, rows.row_p, rows.row_n, rows.pself
    rew, known = rows.qrew, rows.qknown
    n = policy.shape[0]
    size = n
    for x in range(n):
        a = policy[x]
        if a >= 0 and known[x, a]:
            size += row_n[x, a]
    entry_rows = np.empty(size, dtype=np.int64)
    cols = np.empty(size, dtype=np.int64)
    vals = np.empty(size)
    rhs = np.empty(n)
    k = 0
    for x in range(n):
        a = policy[x]
        entry_rows[k], cols[k] = x, x
        if a < 0 or not known[x, a]:
            vals[k], rhs[x] = 1.0, floor if a < 0 else v_max
            k += 1
            continue
        vals[k], rhs[x] = 1.0 - pself[x, a], rew[x, a]
        k += 1
        s = rows.row_start[x, a]
        for j in range(s, s + row_n[x, a]):
            entry_rows[k], cols[k], vals[k] = x, row_idx[j], -row_p[j]
            k += 1
    return PolicySystem(entry_rows, cols, vals, rhs)


class Planned(NamedTuple):
    """What a planning call did."""

    backups: int
    """State-action backups (the call converged iff fewer than its `max_backups`)."""
    jumps: int
    """Jumps to the exact value of the greedy policy."""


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
) -> Planned:
    """`plan_worklist` in slices of `jump_backups`; after a slice that did not converge, jump to the
    exact value of the greedy policy; the call converged iff backups < max_backups. `scan_all=False`
    is for a call after one that converged (see `plan_worklist`); every slice after the first scans
    all states."""
    backups = jumps = 0
    while True:
        budget = min(max(1, jump_backups), max_backups - backups)
        done = _worklist(
            V, C, seeds, tuple(mdp.rows), tuple(mdp.inf), tuple(mdp.far), v_max, floor, theta, budget, 1.0,
            scan_all,
        )  # fmt: skip
        scan_all = True
        backups += done
        if done < budget or backups >= max_backups:
            return Planned(backups, jumps)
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
    linear = policy_system(policy, mdp, v_max, floor)
    n = V.shape[0]
    system = scipy.sparse.csr_matrix((linear.vals, (linear.rows, linear.cols)), shape=(n, n))
    # BiCGSTAB from the current V: far cheaper on mc3d than a direct solve (docs/performance.md).
    value, info = scipy.sparse.linalg.bicgstab(system, linear.rhs, x0=V.copy(), rtol=1e-12, maxiter=2000)
    if info != 0 or not np.all(np.isfinite(value)):
        value = scipy.sparse.linalg.spsolve(system.tocsc(), linear.rhs)
    V[:] = np.clip(value, floor, v_max)
    exact_sums(np.arange(n), V, C, mdp)


@nb.njit(cache=True)
def _worklist(V, C, seeds, rows_t, inf_t, far_t, v_max, floor, theta, max_backups, hot, scan_all):
    """`planner.plan_worklist` with the model's parts as plain tuples, named again here (`plain.py`):
    a step plans once."""
    mdp = PlannerModel(CompactRows(*rows_t), Influence(*inf_t), FarIndex(*far_t))
    return plan_worklist(V, C, seeds, mdp, v_max, floor, theta, max_backups, hot, scan_all)
