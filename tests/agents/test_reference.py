"""The fast Fitted R-MAX held to the plain reference (`fitted_rmax/reference.py`) on tiny grids.

The same instances go to both: the fast agent observes them one at a time (its
model updated incrementally, its values planned warm after each), the reference
fits them at once and solves from V_max. Both solve to `RESIDUAL`; the rows
must agree to rounding, the values within `VALUE_TOL`, and the greedy actions
wherever the choice is clear (`clear`). The fast model is read through its
agent (`observe`, `act`, `V`, `residual()`, `value_snapshot()`), its model's
`evaluate`, and one helper for its rows (`fast_rows`).
"""

from __future__ import annotations

import doctest
from typing import Any

import numpy as np
import pytest

from pipeline import tasks
from pipeline.agents import AGENTS, make_agent
from pipeline.agents.fitted_rmax import reference
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.config import resolve_config
from pipeline.agents.fitted_rmax.reference import ReferenceLearner, ReferenceModel, Rows
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.tasks.spec import Action, TaskSpec, Variable

RESIDUAL = 1e-10
"""Both learners plan until their Bellman residual is at most this."""
VALUE_TOL = 1e-6
"""Values agree within this. Undiscounted, a residual eps leaves V within about eps times the steps to an
exit of the fixed point; on these grids that is hundreds of steps at most."""
ROW_TOL = 1e-12
"""Rows agree to rounding: the same sums in another order."""

CASES: dict[str, tuple[str, int, dict[str, Any]]] = {
    "mc2d": (
        "mc2d-standard",
        40,
        {"points.x": 5, "grid_points": 4, "breadth": 0.3, "threshold": 1.5},
    ),
    "mc2d-min-weight": (
        "mc2d-standard",
        60,
        {
            "points.x": 6,
            "grid_points": 5,
            "breadth": 0.2,
            "threshold": 1.0,
            "min_fraction": 0.2,
            "min_weight": 0.05,
        },
    ),
    "mc3d": ("mc3d", 150, {"grid_points": 3, "breadth": 0.5, "threshold": 1.0}),
}
"""Task, instances and Fitted R-MAX options (tiny grids); every case also plans to `RESIDUAL`."""


class NearestSource:
    """A fixed set of translated instances (raw target units, one action each), answered nearest first
    in scaled distance (ties by order), `round_size` at a time: TIMBREL's index in miniature."""

    def __init__(self, task: TaskSpec, instances: list[Transition], round_size: int = 2) -> None:
        self.task, self.instances, self.round_size = task, instances, round_size

    def neighbours(self, xs: np.ndarray, action: int, k: int) -> Neighbours:
        mine = [t for t in self.instances if t.action == action]
        d = self.task.n_dims
        out = Neighbours(
            np.zeros((len(xs), k, d)), np.zeros((len(xs), k, d)), np.zeros((len(xs), k)),
            np.zeros((len(xs), k), bool), np.zeros((len(xs), k), bool), self.round_size,
        )  # fmt: skip
        states = self.task.scale(np.array([t.state for t in mine]).reshape(-1, d))
        for q, x in enumerate(self.task.scale(xs)):
            near = np.argsort(np.sqrt(((states - x) ** 2).sum(axis=1)), kind="stable")[:k]
            for j, i in enumerate(near):
                t = mine[i]
                out.states[q, j], out.next_states[q, j] = t.state, t.next_state
                out.rewards[q, j], out.terminated[q, j], out.valid[q, j] = t.reward, t.terminated, True
        return out


def instances(task: TaskSpec, n: int, seed: int) -> list[Transition]:
    """n made-up instances, reward -1: small random effects, some velocity resets (a jump past the rows'
    stencil, as a wall makes), some ending at the goal, some leaving the ranges (phi^X clamps them)."""
    rng = np.random.default_rng(seed)
    low, span = task.low, task.high - task.low
    velocity = np.array([v.unit == "position/step" for v in task.variables])
    goal = {task.index(name): threshold for name, threshold in task.goal or ()}
    out = []
    for i in range(n):
        s = low + rng.uniform(0.0, 1.0, task.n_dims) * span
        nxt = s + rng.normal(0.0, 0.04, task.n_dims) * span
        terminated = False
        if i % 6 == 1:  # a wall: the velocities drop to 0
            nxt = np.where(velocity, 0.0, nxt)
        elif i % 6 == 4:  # at the goal's edge, moving in
            for k, threshold in goal.items():
                s[k] = threshold - 0.02 * span[k]
                nxt[k] = threshold + 0.01 * span[k]
            terminated = True
        out.append(Transition(s, int(rng.integers(task.n_actions)), -1.0, nxt, terminated, False))
    return out


def fast_rows(agent: FittedRMaxAgent) -> Rows:
    """The fast model's rows as the reference lays them out. The one place that reads the fast model's
    arrays (the planner's `FittedModel.mdp()` and the source counts): a rename there is fixed here."""
    m, mdp = agent.model, agent.model.mdp().rows
    n, na = mdp.qknown.shape
    successors = np.zeros((n, na, n))
    for x in range(n):
        for a in range(na):
            start = mdp.row_start[x, a]
            for j in range(start, start + mdp.row_n[x, a]):
                successors[x, a, mdp.row_idx[j]] += mdp.row_p[j]
            successors[x, a, x] += mdp.pself[x, a]
    successors /= agent.bounds.gamma  # the fast rows hold gamma P (rows.py); the reference's P
    known = mdp.qknown.copy()
    terminal = np.where(known, 1.0 - successors.sum(axis=2), 0.0)  # the rest of a row's mass is s_term's
    weight = np.full((n, na), np.nan)  # not compared: the fast model keeps its own instances' weight only
    return Rows(known, weight, mdp.qrew.copy(), successors, terminal, m.row_stats.nsrc.T.copy())


def fast_agent(
    task: TaskSpec, options: dict[str, Any], seen: list[Transition], source: InstanceSource | None = None
) -> FittedRMaxAgent:
    agent = make_agent("fitted-rmax", task, 0, {**options, "residual": RESIDUAL}, source)
    assert isinstance(agent, FittedRMaxAgent)
    for t in seen:
        agent.observe(t)
    return agent


def reference_of(
    task: TaskSpec, options: dict[str, Any], seen: list[Transition], source: InstanceSource | None = None
) -> ReferenceModel:
    cfg, _ = resolve_config(task, {**options, "residual": RESIDUAL})
    return ReferenceModel(task, cfg, seen, source)


def assert_same_rows(fast: Rows, ref: Rows) -> None:
    assert np.array_equal(fast.known, ref.known), "known (x, a) differ"
    assert fast.known.any() and not fast.known.all(), "a case should have known and unknown rows"
    assert np.array_equal(fast.n_source, ref.n_source), "source instances used differ"
    assert np.allclose(fast.reward, ref.reward, rtol=0, atol=ROW_TOL)
    assert np.allclose(fast.successors, ref.successors, rtol=0, atol=ROW_TOL)
    assert np.allclose(fast.terminal, ref.terminal, rtol=0, atol=ROW_TOL)


def clear(q: np.ndarray, v_max: float) -> np.ndarray:
    """Where the greedy action of a row of q is clear: the best leads the second best by more than twice
    `VALUE_TOL`, or the best is V_max (an unknown action; known ones cost at least 1 here), which both
    learners give exactly, so that exact ties go to the lowest index in both. Exact ties of known actions
    are not clear: their Q are equal only up to rounding."""
    top = np.sort(q, axis=-1)
    return (top[..., -1] - top[..., -2] > 2 * VALUE_TOL) | (top[..., -1] == v_max)


def assert_same_values_and_actions(agent: FittedRMaxAgent, ref: ReferenceModel, seed: int) -> None:
    V = ref.solve(RESIDUAL)
    assert np.abs(ref.backup(V) - V).max() <= RESIDUAL
    assert agent.residual() <= 10 * RESIDUAL  # the warm sums' own test, checked with the plain operator
    assert np.abs(agent.V - V).max() <= VALUE_TOL
    assert V.min() < ref.bounds.v_max - 1.0  # the values say something
    # Over the grid: the snapshot's flags, the planner's Q and its greedy actions.
    n, na = len(ref.X), ref.task.n_actions
    snapshot = agent.value_snapshot()
    assert np.array_equal(snapshot.known.reshape(n, na), ref.rows.known)
    assert np.array_equal(snapshot.from_source.reshape(n, na), ref.rows.n_source > 0)
    q_fast, q_ref = snapshot.q.reshape(n, na), ref.q_grid(V)
    assert np.abs(q_fast - q_ref).max() <= VALUE_TOL
    sure = clear(q_ref, ref.bounds.v_max)
    assert sure.sum() > n // 2
    assert np.array_equal(q_fast[sure].argmax(axis=1), q_ref[sure].argmax(axis=1))
    # At continuous states: acting's Q from the same V agrees to rounding; the actions where clear.
    rng = np.random.default_rng(seed)
    task = ref.task
    states = task.low + rng.uniform(0.0, 1.0, (24, task.n_dims)) * (task.high - task.low)
    decided = 0
    for s in states:
        assert np.abs(agent.model.evaluate(s, agent.V) - ref.q(s, agent.V)).max() <= 1e-9
        q = ref.q(s, V)
        if clear(q, ref.bounds.v_max):
            assert agent.act(s) == ref.greedy(s, V), s
            decided += 1
    assert decided > len(states) // 2


@pytest.mark.parametrize("case", CASES)
def test_the_fast_learner_has_the_references_rows_values_and_actions(case: str) -> None:
    task_id, n, options = CASES[case]
    task = tasks.get_spec(task_id)
    seen = instances(task, n, seed=1)
    agent, ref = fast_agent(task, options, seen), reference_of(task, options, seen)
    assert ref.rows.terminal.max() > 0.1, "some rows should end at the goal"
    assert_same_rows(fast_rows(agent), ref.rows)
    assert_same_values_and_actions(agent, ref, seed=2)


def test_with_source_instances_the_fast_learner_has_the_references_rows_values_and_actions() -> None:
    task = tasks.get_spec("mc2d-standard")
    options = {**CASES["mc2d"][2], "max_source_instances": 5, "transfer_guard": "none"}  # the paper's TIMBREL
    source = NearestSource(task, instances(task, 60, seed=3))
    seen = instances(task, 30, seed=1)
    agent, ref = fast_agent(task, options, seen, source), reference_of(task, options, seen, source)
    used = ref.rows.n_source
    assert used.any() and (ref.rows.known & (used == 0)).any()  # rows with and without source instances
    assert_same_rows(fast_rows(agent), ref.rows)
    assert_same_values_and_actions(agent, ref, seed=4)


ANGLE = TaskSpec(
    id="angle",
    gym_id="none",
    variables=(Variable("theta", -np.pi, np.pi, "rad", 2 * np.pi), Variable("v", -1.0, 1.0)),
    actions=(Action("push"), Action("coast"), Action("pull")),
    max_episode_steps=50,
    reward_range=(-1.0, -1.0),
    discount=0.9,
)
"""A discounted task with an angle that wraps (defined here: no built-in task has one yet)."""


def test_with_a_discount_and_an_angle_that_wraps_the_fast_learner_has_the_references_rows_and_values() -> (
    None
):
    options = {"points.theta": 5, "grid_points": 4, "breadth": 0.3, "threshold": 1.5}
    seen = instances(ANGLE, 50, seed=1)
    assert any(abs(t.next_state[0]) > np.pi for t in seen), "some instances should step across the seam"
    agent, ref = fast_agent(ANGLE, options, seen), reference_of(ANGLE, options, seen)
    assert agent.bounds.gamma == ref.bounds.gamma == 0.9 and agent.bounds.floor == pytest.approx(-10.0)
    assert_same_rows(fast_rows(agent), ref.rows)
    assert_same_values_and_actions(agent, ref, seed=2)


def test_a_reference_that_differs_is_caught() -> None:
    """The comparison can fail: a reference 5% broader, or with a lower threshold, has other rows."""
    task_id, n, options = CASES["mc2d"]
    task = tasks.get_spec(task_id)
    seen = instances(task, n, seed=1)
    fast = fast_rows(fast_agent(task, options, seen))
    broader = reference_of(task, {**options, "breadth": options["breadth"] * 1.05}, seen)
    with pytest.raises(AssertionError):
        assert_same_rows(fast, broader.rows)
    lower = reference_of(task, {**options, "threshold": options["threshold"] * 0.9}, seen)
    with pytest.raises(AssertionError, match="known"):
        assert_same_rows(fast, lower.rows)
    assert not np.allclose(
        broader.solve(RESIDUAL), reference_of(task, options, seen).solve(RESIDUAL), atol=VALUE_TOL
    )


def test_the_reference_learner_acts_as_the_fast_one_on_mountain_car() -> None:
    """Algorithm 1 run step by step on mc2d: both learners see the same transitions (the fast one's
    actions) and choose the same action wherever the reference's choice is clear."""
    task = tasks.get_spec("mc2d-standard")
    options = {**CASES["mc2d"][2], "residual": RESIDUAL}
    cfg, _ = resolve_config(task, options)
    fast, ref = fast_agent(task, options, []), ReferenceLearner(task, cfg)
    env = tasks.make("mc2d-standard", seed=0)
    state, _ = env.reset(seed=0)
    decided = 0
    for _ in range(40):
        action = fast.act(state)
        q = ref.model.q(state, ref.V)
        if clear(q, cfg.v_max):
            assert action == ref.act(state)
            decided += 1
        nxt, reward, terminated, truncated, _ = env.step(action)
        t = Transition(np.asarray(state), action, float(reward), np.asarray(nxt), terminated, truncated)
        fast.observe(t)
        ref.observe(t)
        state = nxt
    assert decided > 25
    assert np.abs(fast.V - ref.V).max() <= VALUE_TOL


def test_the_docstring_example_runs() -> None:
    result = doctest.testmod(reference)
    assert result.attempted > 0 and result.failed == 0


def test_the_reference_is_no_agent_of_the_registry() -> None:
    assert ReferenceLearner.name not in AGENTS
    assert all(getattr(factory, "__module__", "") != reference.__name__ for factory in AGENTS.values())
