"""The planner on a tiny MDP with known values; incremental planning equals planning from scratch."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.agents.fitted_rmax.compact import compact_rows, empty_compact_rows
from pipeline.agents.fitted_rmax.farindex import empty_far_index
from pipeline.agents.fitted_rmax.grid import StateGrid
from pipeline.agents.fitted_rmax.influence import empty_influence, update_influence
from pipeline.agents.fitted_rmax.jumps import no_exit_states, plan_with_jumps
from pipeline.agents.fitted_rmax.planner import PlannerModel, bellman_residual, plan_worklist, value_iteration
from pipeline.agents.fitted_rmax.rows import RowStats, Stencil

V_MAX, FLOOR = 0.0, -1e4


def chain_mdp(unknown_at: int | None = None) -> tuple[PlannerModel, StateGrid]:
    """5 states in a row. Action 0 moves right (from the last state: terminates); action 1 moves right
    with probability 0.5 and stays otherwise. Reward -1. Optionally action 1 is unknown at one state."""
    grid = StateGrid((5,))
    P, known = np.zeros((2, grid.size, grid.width)), np.ones((2, grid.size), dtype=np.bool_)
    for x in range(grid.size - 1):
        P[0, x, 2] = 1.0  # offset +1
        P[1, x, 2], P[1, x, 1] = 0.5, 0.5
    P[1, grid.size - 1, 1] = 0.5  # last state: the rest of the mass terminates
    if unknown_at is not None:
        known[1, unknown_at], P[1, unknown_at] = False, 0.0
    return build_mdp(grid, P, known), grid


def loop_mdp(leak: float = 0.0) -> tuple[PlannerModel, StateGrid]:
    """5 states; state 0 exits (action 1 stays or terminates, 0.5 each). States 1 and 2 step left with
    action 1, right with action 0; states 3 and 4 only step into each other, and state 4 terminates
    with probability `leak`: with 0, a closed loop whose floored value is the floor; with a small
    leak, a loop worth about -2 / leak that plain backups approach at rate 1 - leak."""
    grid = StateGrid((5,))
    P, known = np.zeros((2, grid.size, grid.width)), np.ones((2, grid.size), dtype=np.bool_)
    P[0, 0, 2], P[1, 0, 1] = 1.0, 0.5
    for x in (1, 2):
        P[0, x, 2], P[1, x, 0] = 1.0, 1.0  # offsets +1, -1
    P[:, 3, 2] = 1.0
    P[:, 4, 0] = 1.0 - leak
    return build_mdp(grid, P, known), grid


def build_mdp(grid: StateGrid, P: np.ndarray, known: np.ndarray) -> PlannerModel:
    """The planner's arrays for stencil rows P (actions, states, 3^k), reward -1 where known, 0 else."""
    na, n, w = P.shape
    rew = np.where(known, -1.0, 0.0)
    heap = n * na * 4
    rows = empty_compact_rows(n, na)._replace(
        row_idx=np.zeros(heap, dtype=np.int32), row_p=np.zeros(heap), row_off=np.zeros(heap, dtype=np.int32)
    )
    xs = np.arange(n, dtype=np.int64)
    for a in range(na):
        dense = Stencil(P[a], np.full((n, 1), -1, dtype=np.int64), np.zeros((n, 1)))
        stats = RowStats(np.zeros(n), rew[a], known[a], np.zeros(n, dtype=np.int64))
        assert compact_rows(a, xs, dense, stats, grid.neighbours, grid.center, rows) == (0, 0)
    inf = empty_influence(n, w, na, entries=2 * n * w)  # room for every list to move once
    for a in range(na):
        update_influence(xs, a, rows, inf, False)
    rev = empty_far_index(n)  # no far entries
    return PlannerModel(rows, inf, rev)


_SUMS: dict[int, np.ndarray] = {}


def _plan(mdp: PlannerModel, grid: StateGrid, V: np.ndarray, seeds: np.ndarray, theta: float) -> int:
    """Plan with warm sums kept per V array, as the agent keeps them."""
    C = _SUMS.setdefault(id(V), np.zeros((grid.size, 2)))
    return plan_worklist(V, C, seeds, mdp, V_MAX, FLOOR, theta, 10**7)


def test_chain_values_are_steps_to_the_end() -> None:
    mdp, grid = chain_mdp()
    V = np.zeros(grid.size)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-9)
    assert np.allclose(V, [-5, -4, -3, -2, -1])
    assert bellman_residual(V, mdp, V_MAX, FLOOR) <= 1e-9


def test_an_unknown_action_is_worth_v_max() -> None:
    mdp, grid = chain_mdp(unknown_at=2)
    V = np.zeros(grid.size)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-9)
    assert np.allclose(V, [-2, -1, 0, -2, -1])


def test_self_loops_are_solved_exactly() -> None:
    mdp, grid = chain_mdp()
    # At the last state both actions now stay with 0.5 and terminate with 0.5: V = -1 / (1 - 0.5) = -2,
    # found in one backup from any start (plain value iteration would only approach it).
    pself = mdp.rows.pself
    pself[4, 0] = 0.5
    V = np.full(grid.size, -100.0)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-12)
    assert V[4] == -2.0
    assert np.allclose(V, [-6, -5, -4, -3, -2])
    sweeps = value_iteration(np.full(grid.size, -100.0), mdp, V_MAX, FLOOR, 1e-12, 10_000)
    assert sweeps > 20  # the plain operator needs many sweeps for the same answer


def test_value_iteration_from_scratch_agrees() -> None:
    mdp, grid = chain_mdp()
    V = np.zeros(grid.size)
    sweeps = value_iteration(V, mdp, V_MAX, FLOOR, 1e-9, 10_000)
    assert sweeps < 10_000
    assert np.allclose(V, [-5, -4, -3, -2, -1], atol=1e-6)


def test_warm_replanning_after_a_change_matches_planning_from_scratch() -> None:
    mdp, grid = chain_mdp()
    V = np.zeros(grid.size)
    _plan(mdp, grid, V, np.arange(grid.size), 1e-9)
    # The model of state 3 changes: action 0 now terminates at once.
    row_n, pself = mdp.rows.row_n, mdp.rows.pself
    row_n[3, 0] = 0
    pself[3, 0] = 0.0
    backups = _plan(mdp, grid, V, np.array([3]), 1e-9)
    fresh = np.zeros(grid.size)
    value_iteration(fresh, mdp, V_MAX, FLOOR, 1e-12, 10_000)
    assert np.allclose(V, fresh, atol=1e-6)
    assert np.allclose(V, [-4, -3, -2, -1, -1])
    assert backups < 2 * grid.size * 2 * 3  # only the changed state and its predecessors were touched


ALL_ACTIONS = np.full(5, -2, dtype=np.int64)


def test_closed_loops_without_an_exit_are_found() -> None:
    mdp, _ = loop_mdp()
    assert no_exit_states(mdp, ALL_ACTIONS).tolist() == [False, False, False, True, True]
    assert not no_exit_states(loop_mdp(leak=1e-3)[0], ALL_ACTIONS).any()
    # Under one policy: action 1 everywhere still exits at state 0; action 0 runs into the loop.
    assert no_exit_states(mdp, np.array([0, 0, 0, 0, 0])).all()
    assert no_exit_states(mdp, np.array([1, 1, 1, 0, 0])).tolist() == [False, False, False, True, True]
    assert no_exit_states(mdp, np.array([-1, 0, 0, 0, 0])).tolist() == [False, True, True, True, True]
    mdp, _ = chain_mdp(unknown_at=3)  # an unknown action is an exit too
    assert not no_exit_states(mdp, np.array([0, 0, 0, 1, 1])).any()


@pytest.mark.parametrize("leak", [0.0, 1e-3])
def test_jumps_reach_the_fixed_point_of_plain_sweeps_in_far_fewer_backups(leak: float) -> None:
    mdp, grid = loop_mdp(leak)
    exact = np.zeros(grid.size)
    value_iteration(exact, mdp, V_MAX, FLOOR, 1e-10, 10**7)
    if leak == 0.0:
        assert np.allclose(exact, [-2.0, -3.0, -4.0, FLOOR, FLOOR])
    else:
        assert -2.0 / leak - 10 < exact[3] < -2.0 / leak + 10
    V, C = np.zeros(grid.size), np.zeros((grid.size, 2))
    seeds = np.arange(grid.size)
    backups, jumps = plan_with_jumps(V, C, seeds, mdp, V_MAX, FLOOR, 1e-9, 10**8, 20 * 10)
    assert jumps >= 1
    assert np.allclose(V, exact, atol=1e-6)
    assert bellman_residual(V, mdp, V_MAX, FLOOR) <= 1e-9
    slow_V, slow_C = np.zeros(grid.size), np.zeros((grid.size, 2))
    slow, no_jumps = plan_with_jumps(slow_V, slow_C, seeds, mdp, V_MAX, FLOOR, 1e-9, 10**8, 10**8)
    assert no_jumps == 0 and np.allclose(slow_V, exact, atol=1e-4)
    assert slow > 20 * backups


def test_a_call_that_converges_within_its_slice_never_jumps() -> None:
    mdp, grid = chain_mdp()
    V, C = np.zeros(grid.size), np.zeros((grid.size, 2))
    _, jumps = plan_with_jumps(V, C, np.arange(grid.size), mdp, V_MAX, FLOOR, 1e-9, 10**7, 10**4)
    assert jumps == 0 and np.allclose(V, [-5, -4, -3, -2, -1])
