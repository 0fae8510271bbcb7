"""Fitted R-MAX with a discount and with variables that wrap, on tiny tasks defined here.

A chain whose values are known sums of gamma^t r; a task paying +1 a step that plans to 1 / (1 - gamma)
where undiscounted planning is refused; neighbours, successors and interpolation across a seam.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest

from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.averager import nearest_first, reach_bound
from pipeline.agents.fitted_rmax.buckets import BUCKET_CELLS, BucketIndex, bucket_nearest_first
from pipeline.agents.fitted_rmax.config import (
    FittedRMaxConfig,
    default_settings,
    planning_bounds,
    resolve_config,
)
from pipeline.agents.fitted_rmax.grid import StateGrid, interpolate
from pipeline.agents.fitted_rmax.reference import ReferenceModel
from pipeline.core.agent import Transition
from pipeline.experiments.sensitivity import SENSITIVITY, TASK_BREADTHS, TASK_THRESHOLDS, sensitivity_for
from pipeline.tasks.spec import Action, TaskSpec, Variable

LINE = TaskSpec(
    id="chain",
    gym_id="none",
    variables=(Variable("x", 0.0, 1.0),),
    actions=(Action("right"),),
    max_episode_steps=10,
    reward_range=(-1.0, -1.0),
)
"""One variable on a line, one action: a chain."""
PAYS = TaskSpec(
    id="pays",
    gym_id="none",
    variables=(Variable("x", 0.0, 1.0),),
    actions=(Action("stay"), Action("other")),
    max_episode_steps=10,
    reward_range=(0.0, 1.0),
    discount=0.9,
    success="truncated",
)
"""+1 a step for staying alive, discounted."""
ANGLE = TaskSpec(
    id="angle",
    gym_id="none",
    variables=(Variable("theta", -math.pi, math.pi, "rad", 2 * math.pi), Variable("v", -1.0, 1.0)),
    actions=(Action("push"), Action("pull")),
    max_episode_steps=10,
    reward_range=(-1.0, 0.0),
    discount=0.9,
)
"""An angle that wraps beside a velocity on a line."""
EXACT = {"breadth": 0.05, "threshold": 0.5, "residual": 1e-12}
"""Each grid point sees only the instance at it (neighbours a quarter apart weigh e^-25)."""


def observe_all(agent: FittedRMaxAgent, seen: list[Transition]) -> FittedRMaxAgent:
    for t in seen:
        agent.observe(t)
    return agent


def agent_for(task: TaskSpec, options: Mapping[str, object]) -> FittedRMaxAgent:
    cfg, preset = resolve_config(task, {"grid_points": 5, **options})
    return FittedRMaxAgent(task, cfg, preset=preset)


def chain(reward: float) -> list[Transition]:
    """x = 0, 1/4, ..., 1 step right by 1/4; the last two terminate."""
    xs = np.linspace(0.0, 1.0, 5)
    return [
        Transition(np.array([x]), 0, reward, np.array([min(x + 0.25, 1.0)]), bool(x >= 0.75), False)
        for x in xs
    ]


@pytest.mark.parametrize("gamma", [0.9, 0.5])
def test_a_discounted_chain_is_worth_the_discounted_sum_of_its_rewards(gamma: float) -> None:
    agent = observe_all(agent_for(LINE, {**EXACT, "discount": gamma}), chain(-1.0))
    steps_to_end = np.array([4, 3, 2, 1, 1])  # x = 0 takes 4 steps, x = 3/4 and x = 1 one
    want = -np.array([sum(gamma**t for t in range(n)) for n in steps_to_end])
    assert np.allclose(agent.V, want, atol=1e-9)
    assert agent.residual() <= 1e-9
    assert agent.bounds.gamma == gamma and agent.bounds.floor == pytest.approx(-1 / (1 - gamma))


def test_undiscounted_the_chain_counts_its_steps() -> None:
    agent = observe_all(agent_for(LINE, EXACT), chain(-1.0))
    assert np.allclose(agent.V, [-4, -3, -2, -1, -1], atol=1e-9)
    assert agent.bounds.v_max == 0.0 and agent.bounds.floor == FittedRMaxConfig().value_floor


def test_a_task_paying_each_step_plans_to_one_over_one_minus_gamma() -> None:
    """+1 a step, never ending: every known point is worth 1 / (1 - 0.9) = 10; unknown ones V_max, also 10."""
    xs = np.linspace(0.0, 1.0, 5)
    stay = [Transition(np.array([x]), 0, 1.0, np.array([x]), False, False) for x in xs[:3]]
    agent = observe_all(agent_for(PAYS, EXACT), stay)
    assert agent.bounds == planning_bounds(PAYS, agent.cfg)
    assert agent.bounds.v_max == pytest.approx(10.0) and agent.bounds.floor == 0.0
    assert np.allclose(agent.V, 10.0, atol=1e-9)
    # A worse action somewhere: where it is the only one known it is worth 0.5 / (1 - 0.9) = 5.
    half = [Transition(np.array([x]), a, 0.5, np.array([x]), False, False) for x in xs[3:] for a in (0, 1)]
    agent = observe_all(agent_for(PAYS, EXACT), half)
    assert np.allclose(agent.V[3:], 5.0, atol=1e-9) and np.allclose(agent.V[:3], 10.0)
    assert agent.residual() <= 1e-9


def test_positive_rewards_without_a_discount_are_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match=r"task pays .* undiscounted .* set a discount < 1") as caught:
        agent_for(PAYS, {"discount": 1.0})
    assert "\n" not in str(caught.value)
    with pytest.raises(ValueError, match="discount must lie in"):
        resolve_config(PAYS, {"discount": 1.5})
    with pytest.raises(ValueError, match="expected a number"):
        resolve_config(PAYS, {"discount": "often"})
    assert resolve_config(PAYS, {"discount": "task"})[0].discount is None


def test_the_reference_solves_the_discounted_chain_alike() -> None:
    cfg, _ = resolve_config(LINE, {"grid_points": 5, **EXACT, "discount": 0.9})
    ref = ReferenceModel(LINE, cfg, chain(-1.0))
    fast = observe_all(FittedRMaxAgent(LINE, cfg), chain(-1.0))
    assert np.allclose(ref.solve(1e-12), fast.V, atol=1e-9)


# --- variables that wrap ---------------------------------------------------------------------------------


def test_the_grid_of_a_variable_that_wraps_is_a_circle() -> None:
    grid = StateGrid((4, 3), (True, False))
    assert np.allclose(np.unique(grid.states[:, 0]), [0, 0.25, 0.5, 0.75])  # 1 is 0: no grid value
    first, last = 0 * 3 + 1, 3 * 3 + 1  # theta = 0 and 3/4, v in the middle
    offset_left = int(np.flatnonzero((grid.offsets == [-1, 0]).all(axis=1))[0])
    assert grid.neighbours[first, offset_left] == last  # one step left of the first value is the last
    values = np.zeros(grid.size)
    values[first], values[last] = 1.0, 3.0
    # Halfway across the seam: the mean of the last value and the first, either side of 1 = 0.
    for y in (0.875, -0.125, 1.875):
        assert interpolate(values, np.array([y, 0.5]), grid.points, grid.strides, grid.period) == 2.0
    line = StateGrid((4, 3))
    assert interpolate(values, np.array([0.875, 0.5]), line.points, line.strides, line.period) != 2.0
    with pytest.raises(ValueError, match="at least 3"):
        StateGrid((2, 3), (True, False))


def test_states_either_side_of_the_seam_are_neighbours() -> None:
    states = np.array([[0.98, 0.5], [0.5, 0.5], [0.06, 0.5]])
    q, period = np.array([0.01, 0.5]), np.array([1.0, 0.0])
    idx, dist = np.zeros(12, dtype=np.int64), np.full(12, np.inf)
    inc, total = nearest_first(q, states, 3, 0.05**2, 0.01, 0.0, idx, dist, period)
    assert inc == 2 and idx[:2].tolist() == [0, 2] and np.allclose(dist[:2], [0.03, 0.05])
    assert total == pytest.approx(np.exp(-((0.03 / 0.05) ** 2)) + np.exp(-1.0))
    idx[:], dist[:] = 0, np.inf
    nearest_first(q, states, 3, 0.05**2, 0.01, 0.0, idx, dist, np.zeros(2))
    assert idx[0] == 2 and dist[0] == pytest.approx(0.05)  # on a line the far side is 0.97 away
    # With a min_weight, the bound on the points one instance reaches counts the circle's cells.
    assert reach_bound(np.array([9]), 0.2**2, 0.01, np.array([1.0])) >= reach_bound(
        np.array([9]), 0.2**2, 0.01
    )


@pytest.mark.parametrize(
    ("dims", "b", "mf", "mw"), [(2, 0.1, 0.1, 0.0), (3, 0.3, 0.1, 0.0), (2, 0.05, 0.01, 0.01)]
)
def test_the_bucket_query_wraps_as_the_brute_force_does(dims: int, b: float, mf: float, mw: float) -> None:
    """Clusters on the seam, some dense enough to split their cells, queries either side of it."""
    rng = np.random.default_rng(dims)
    period = np.zeros(dims)
    period[0] = 1.0
    cells = BUCKET_CELLS[dims]
    centres = rng.random((6, dims))
    centres[:3, 0] = [0.0, 0.995, 0.5 / cells]
    dense = np.concatenate([c + rng.normal(0, 0.004, (600, dims)) for c in centres])
    states = np.concatenate([dense, rng.random((300, dims))])
    states[:, 0] %= 1.0
    states[:, 1:] = np.clip(states[:, 1:], 0.0, 1.0)
    index = BucketIndex.of(states, len(states), cells)
    assert index.splits >= 1
    queries = np.concatenate([centres + rng.normal(0, 0.01, centres.shape), rng.random((20, dims))])
    queries[:, 0] %= 1.0
    queries = np.concatenate([queries, [[1.0 - 1e-9, *([0.5] * (dims - 1))], [0.0, *([0.5] * (dims - 1))]]])
    k = int(np.floor(1 / mf)) + 2
    wrapped_somewhere = False
    for q in np.clip(queries, 0.0, 1.0 - 1e-12):
        idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
        inc, total = nearest_first(q, states, len(states), b * b, mf, mw, idx, dist, period)
        bidx, bdist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
        binc, btotal = bucket_nearest_first(
            q, states, index.arrays(), cells, b * b, mf, mw, bidx, bdist, period
        )
        assert (binc, bidx[:binc].tolist(), bdist[:binc].tolist()) == (
            inc,
            idx[:inc].tolist(),
            dist[:inc].tolist(),
        )
        assert btotal == total
        wrapped_somewhere |= bool((np.abs(states[idx[:inc], 0] - q[0]) > 0.5).any())
    assert wrapped_somewhere, "some query should find instances across the seam"


def seam_instances(n: int, seed: int) -> list[Transition]:
    """Small random steps of ANGLE, a third of them starting just before the seam and crossing it."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        theta = math.pi - 0.05 if i % 3 == 0 else rng.uniform(-math.pi, math.pi)
        v = rng.uniform(-1.0, 1.0)
        s = np.array([theta, v])
        nxt = np.array([theta + 0.3 + rng.normal(0, 0.05), v + rng.normal(0, 0.05)])
        nxt[0] = (nxt[0] + math.pi) % (2 * math.pi) - math.pi  # the environment reports it wrapped
        out.append(Transition(s, int(rng.integers(2)), -1.0, nxt, bool(i % 7 == 3), False))
    return out


def test_successors_wrap_across_the_seam_and_the_reference_agrees() -> None:
    options = {"points.theta": 6, "grid_points": 4, "breadth": 0.25, "threshold": 1.0, "residual": 1e-11}
    cfg, _ = resolve_config(ANGLE, options)
    seen = seam_instances(60, seed=5)
    fast = observe_all(FittedRMaxAgent(ANGLE, cfg), seen)
    ref = ReferenceModel(ANGLE, cfg, seen)
    # The last theta value (5/6 of the turn) steps ahead by ~0.3 rad: past the seam its successor lies
    # between the last value and the first, not clamped at the last.
    last = 5 * 4 + 2
    row = ref.rows.successors[last, 0]
    assert ref.rows.known[last, 0] and row[[0 * 4 + 1, 0 * 4 + 2, 0 * 4 + 3]].sum() > 0.05
    V = ref.solve(1e-11)
    assert np.abs(fast.V - V).max() <= 1e-6
    assert V.min() < -2.0
    rng = np.random.default_rng(1)
    for s in np.column_stack([rng.uniform(-math.pi, math.pi, 20), rng.uniform(-1, 1, 20)]):
        assert np.abs(fast.model.evaluate(s, fast.V) - ref.q(s, fast.V)).max() <= 1e-9
    # The same state one turn on is the same state.
    s = np.array([math.pi - 0.02, 0.3])
    assert np.allclose(fast.model.evaluate(s, fast.V), fast.model.evaluate(s - [2 * math.pi, 0.0], fast.V))


def test_a_variable_that_wraps_must_span_one_period() -> None:
    half = TaskSpec(
        id="half",
        gym_id="none",
        variables=(Variable("theta", 0.0, 2.0, "rad", 1.0),),
        actions=(Action("a"),),
        max_episode_steps=5,
        reward_range=(-1.0, -1.0),
    )
    with pytest.raises(ValueError, match="range to be one period"):
        agent_for(half, {})
    with pytest.raises(ValueError, match="at least 3 grid values"):
        agent_for(ANGLE, {"points.theta": 2})


# --- settings for a new task -----------------------------------------------------------------------------


def test_the_default_rule_sets_grid_and_breadth_from_the_variables() -> None:
    assert default_settings(LINE) == {"grid_points": 17, "breadth": 2 / 16}
    four = TaskSpec(
        id="four", gym_id="none", variables=tuple(Variable(n, -1.0, 1.0) for n in "abcd"),
        actions=(Action("a"),), max_episode_steps=5, reward_range=(-1.0, -1.0),
    )  # fmt: skip
    assert default_settings(four) == {"grid_points": 8, "breadth": 2 / 7}
    cfg, preset = resolve_config(ANGLE)
    assert preset == "default" and cfg.grid(ANGLE) == (16, 17)  # the circle: 16 cells of 1/16, as the line's
    assert cfg.breadth == pytest.approx(1 / 8)
    cfg, _ = resolve_config(ANGLE, {"breadth": 0.3, "points.theta": 6})  # options still win
    assert cfg.breadth == 0.3 and cfg.grid(ANGLE) == (6, 17)


def test_sensitivity_maps_any_task_around_its_own_settings() -> None:
    assert sensitivity_for("mc3d") is SENSITIVITY  # the paper's map, its conditions as committed
    exp = sensitivity_for(LINE)
    assert exp.name == "sensitivity-chain" and not any(c.transfers for c in exp.conditions)
    assert len(exp.conditions) == len(TASK_THRESHOLDS) * len(TASK_BREADTHS)
    breadths = sorted({c.options["breadth"] for c in exp.conditions})
    assert breadths == pytest.approx([1 / 16, 2 / 16, 3 / 16])
    baseline = next(c for c in exp.conditions if c.label == exp.baseline)
    assert baseline.options == {"threshold": 1.0, "breadth": 0.125}  # the default rule's own cell
    mc2d = sensitivity_for("mc2d-standard")  # its preset (b = 0.25 = 1.5 spacings of 1/6) is off the map
    assert mc2d.baseline == "mc2d preset" and mc2d.conditions[0].options == {}
    assert sorted({c.options["breadth"] for c in mc2d.conditions[1:]}) == pytest.approx(
        [1 / 6, 2 / 6, 3 / 6], abs=1e-6
    )


def test_task_is_an_option_of_the_sensitivity_experiment_only() -> None:
    from pipeline.commands.experiment import ExperimentConfig, main

    with pytest.raises(ValueError, match="--task applies to experiment sensitivity only"):
        main(ExperimentConfig(name="fig4a", task="mc2d-standard"))
