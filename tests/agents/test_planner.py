"""The planner on a tiny MDP with known values; incremental planning equals planning from scratch."""

from __future__ import annotations

import numpy as np

from pipeline.agents.compact import compact_rows, update_influence
from pipeline.agents.grid import StateGrid
from pipeline.agents.planner import bellman_residual, plan_worklist, value_iteration

V_MAX, FLOOR = 0.0, -1e4


def chain_mdp(unknown_at: int | None = None) -> tuple[tuple[np.ndarray, ...], StateGrid]:
    """5 states in a row. Action 0 moves right (from the last state: terminates); action 1 moves right
    with probability 0.5 and stays otherwise. Reward -1. Optionally action 1 is unknown at one state."""
    grid = StateGrid((5,))
    n, na, w = grid.size, 2, grid.width
    P = np.zeros((na, n, w))
    far_idx, far_p = np.full((na, n, 1), -1, dtype=np.int64), np.zeros((na, n, 1))
    rew, known = np.full((na, n), -1.0), np.ones((na, n), dtype=np.bool_)
    for x in range(n - 1):
        P[0, x, 2] = 1.0  # offset +1
        P[1, x, 2], P[1, x, 1] = 0.5, 0.5
    P[1, n - 1, 1] = 0.5  # last state: the rest of the mass terminates
    if unknown_at is not None:
        known[1, unknown_at], P[1, unknown_at], rew[1, unknown_at] = False, 0.0, 0.0
    rows = (
        np.zeros((n, na, 4), dtype=np.int32), np.zeros((n, na, 4)), np.zeros((n, na, 4), dtype=np.int32),
        np.zeros((n, na), dtype=np.int64), np.zeros((n, na)), np.zeros((n, na)),
        np.zeros((n, na), dtype=np.bool_),
    )  # fmt: skip
    xs = np.arange(n, dtype=np.int64)
    for a in range(na):
        assert (
            compact_rows(
                a, xs, P[a], far_idx[a], far_p[a], rew[a], known[a], grid.neighbours, grid.center, rows
            )
            == 0
        )
    rinfl = np.zeros((n, w, na + 1))
    for a in range(na):
        update_influence(xs, a, rows[0], rows[1], rows[2], rows[3], rinfl, False)
    rev = (np.zeros((n, 1), dtype=np.int64), np.zeros((n, 1)), np.zeros(n, dtype=np.int64))
    row_idx, row_p, _, row_n, pself, rew_c, known_c = rows
    return (grid.neighbours, row_idx, row_p, row_n, pself, rew_c, known_c, rinfl, *rev), grid


_SUMS: dict[int, np.ndarray] = {}


def _plan(
    mdp: tuple[np.ndarray, ...], grid: StateGrid, V: np.ndarray, seeds: np.ndarray, theta: float
) -> int:
    """Plan with warm sums kept per V array, as the agent keeps them."""
    C = _SUMS.setdefault(id(V), np.zeros((grid.size, 2)))
    return plan_worklist(V, C, seeds, mdp, grid.center, V_MAX, FLOOR, theta, 10**7)


def test_chain_values_are_steps_to_the_end() -> None:
    mdp, grid = chain_mdp()
    V = np.zeros(grid.size)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-9)
    assert np.allclose(V, [-5, -4, -3, -2, -1])
    assert bellman_residual(V, mdp, grid.center, V_MAX, FLOOR) <= 1e-9


def test_an_unknown_action_is_worth_v_max() -> None:
    mdp, grid = chain_mdp(unknown_at=2)
    V = np.zeros(grid.size)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-9)
    assert np.allclose(V, [-2, -1, 0, -2, -1])


def test_self_loops_are_solved_exactly() -> None:
    mdp, grid = chain_mdp()
    # At the last state both actions now stay with 0.5 and terminate with 0.5: V = -1 / (1 - 0.5) = -2,
    # found in one backup from any start (plain value iteration would only approach it).
    pself = mdp[4]
    pself[4, 0] = 0.5
    V = np.full(grid.size, -100.0)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-12)
    assert V[4] == -2.0
    assert np.allclose(V, [-6, -5, -4, -3, -2])
    sweeps = value_iteration(np.full(grid.size, -100.0), mdp, grid.center, V_MAX, FLOOR, 1e-12, 10_000)
    assert sweeps > 20  # the plain operator needs many sweeps for the same answer


def test_value_iteration_from_scratch_agrees() -> None:
    mdp, grid = chain_mdp()
    V = np.zeros(grid.size)
    sweeps = value_iteration(V, mdp, grid.center, V_MAX, FLOOR, 1e-9, 10_000)
    assert sweeps < 10_000
    assert np.allclose(V, [-5, -4, -3, -2, -1], atol=1e-6)


def test_warm_replanning_after_a_change_matches_planning_from_scratch() -> None:
    mdp, grid = chain_mdp()
    V = np.zeros(grid.size)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-9)
    # The model of state 3 changes: action 0 now terminates at once.
    row_n, pself = mdp[3], mdp[4]
    row_n[3, 0] = 0
    pself[3, 0] = 0.0
    backups = _plan(mdp, grid, V, np.array([3]), 1e-9)
    fresh = np.zeros(grid.size)
    value_iteration(fresh, mdp, grid.center, V_MAX, FLOOR, 1e-12, 10_000)
    assert np.allclose(V, fresh, atol=1e-6)
    assert np.allclose(V, [-4, -3, -2, -1, -1])
    assert backups < 2 * grid.size * 2 * 3  # only the changed state and its predecessors were touched
