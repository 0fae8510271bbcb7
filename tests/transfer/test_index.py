"""The lazy source index: the paper's worked example, made-up tasks vs brute force, laziness, bad input,
and what Table 1's shared source actions mean for the learner."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.cli import args as cli_args
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.tasks import Action, TaskSpec, Variable, get_spec
from pipeline.transfer import (
    IndexConfig,
    NoSourceDataWarning,
    SourceIndex,
    SourceInstances,
    find_mapping,
)
from pipeline.transfer.index import MERGES
from pipeline.transfer.mapping import parse_mapping

MC2D, MC3D = get_spec("mc2d-standard"), get_spec("mc3d")
LEFT, NEUTRAL, RIGHT = (MC2D.action_index(a) for a in ("left", "neutral", "right"))


def instances(
    task: TaskSpec, rows: list[tuple[list[float], int, float, list[float], bool]]
) -> SourceInstances:
    return SourceInstances(
        task=task,
        state=np.array([r[0] for r in rows], dtype=np.float64),
        action=np.array([r[1] for r in rows], dtype=np.int64),
        reward=np.array([r[2] for r in rows], dtype=np.float64),
        next_state=np.array([r[3] for r in rows], dtype=np.float64),
        terminated=np.array([r[4] for r in rows], dtype=bool),
    )


# --- the paper's worked example (Section 5) ---------------------------------

# x_T in the paper's order (x, y, x_dot, y_dot) = <-0.6, -0.2, 0, 0.1>; ours is (x, x_dot, y, y_dot).
X_T = np.array([[-0.6, 0.0, -0.2, 0.1]])
EXAMPLE_SOURCE = [
    ([-0.61, 0.01], RIGHT, -1.0, [-0.59, 0.02], False),  # the paper's tuple, nearest to (x_T, x_dot_T)
    ([-0.21, 0.065], RIGHT, -1.0, [-0.15, 0.066], False),  # nearest to (y_T, y_dot_T)
    ([-0.60, 0.00], LEFT, -1.0, [-0.61, -0.01], False),  # nearer still, but the wrong action
    ([0.30, -0.05], RIGHT, -1.0, [0.27, -0.049], False),  # a Right tuple far from both
    ([0.50, 0.00], NEUTRAL, -1.0, [0.49, -0.001], False),
]
# Near the first alternative's query point, far from the second's.
SECOND_NEAR_X = ([-0.65, 0.02], RIGHT, -1.0, [-0.63, 0.021], True)


def test_paper_worked_example() -> None:
    index = SourceIndex(find_mapping(MC2D, MC3D), instances(MC2D, EXAMPLE_SOURCE))
    got = index.neighbours(X_T, MC3D.action_index("east"), k=2)
    assert got.valid.tolist() == [[True, True]]
    # (<-0.61, y_T, 0.01, y_dot_T>, East, -1, <-0.59, y_T, 0.02, y_dot_T>) in the paper's order; the
    # paper prints 0.2 for the next x_dot (an erratum: the source tuple's next x_dot is 0.02).
    np.testing.assert_allclose(got.states[0, 0], [-0.61, 0.01, -0.2, 0.1])
    np.testing.assert_allclose(got.next_states[0, 0], [-0.59, 0.02, -0.2, 0.1])
    assert got.rewards[0, 0] == -1.0
    assert not got.terminated[0, 0]
    # The second alternative: y and y_dot from the source, x and x_dot held at x_T.
    np.testing.assert_allclose(got.states[0, 1], [-0.6, 0.0, -0.21, 0.065])
    np.testing.assert_allclose(got.next_states[0, 1], [-0.6, 0.0, -0.15, 0.066])


def test_nearest_merge_orders_by_scaled_distance_and_pairs_by_rounds() -> None:
    mapping = find_mapping(MC2D, MC3D)
    source = instances(MC2D, [*EXAMPLE_SOURCE, SECOND_NEAR_X])
    east = MC3D.action_index("east")
    nearest = SourceIndex(mapping, source, IndexConfig(merge="nearest")).neighbours(X_T, east, k=4)
    pairs = SourceIndex(mapping, source).neighbours(X_T, east, k=4)  # the default: the paper's pairs
    scaled = (nearest.states[0] - MC3D.low) / (MC3D.high - MC3D.low)
    distances = np.linalg.norm(scaled - (X_T[0] - MC3D.low) / (MC3D.high - MC3D.low), axis=1)
    assert np.all(np.diff(distances) > 0)  # nearest first, in the target's own scaled distance
    # nearest: the paper's tuple via x (0.072), the new one via x (0.146), then via y (0.25, 0.51).
    np.testing.assert_allclose(
        nearest.states[0],
        [
            [-0.61, 0.01, -0.2, 0.1],
            [-0.65, 0.02, -0.2, 0.1],
            [-0.6, 0.0, -0.21, 0.065],
            [-0.21, 0.065, -0.2, 0.1],
        ],
    )
    assert nearest.terminated[0].tolist() == [False, True, False, False]
    # pairs: round one is the paper's pair, round two each alternative's second.
    np.testing.assert_allclose(
        pairs.states[0],
        [
            [-0.61, 0.01, -0.2, 0.1],
            [-0.6, 0.0, -0.21, 0.065],
            [-0.65, 0.02, -0.2, 0.1],
            [-0.6, 0.0, -0.65, 0.02],
        ],
    )


def test_whole_pairs_keeps_the_order_of_pairs_and_asks_for_whole_rounds() -> None:
    mapping = find_mapping(MC2D, MC3D)
    source = instances(MC2D, [*EXAMPLE_SOURCE, SECOND_NEAR_X])
    east = MC3D.action_index("east")
    pairs = SourceIndex(mapping, source).neighbours(X_T, east, k=4)
    whole = SourceIndex(mapping, source, IndexConfig(merge="whole-pairs")).neighbours(X_T, east, k=4)
    np.testing.assert_array_equal(whole.states, pairs.states)
    np.testing.assert_array_equal(whole.next_states, pairs.next_states)
    # One instance per alternative of χ_S in a round: the learner adds two at a time.
    assert (pairs.round_size, whole.round_size) == (1, 2)
    # Padded and empty answers carry it too.
    config = IndexConfig(merge="whole-pairs")
    padded = SourceIndex(mapping, source, config).neighbours(X_T, east, k=9)
    assert padded.valid.sum() == 8 and padded.round_size == 2  # 4 Right tuples, 2 alternatives
    no_right = instances(MC2D, [s for s in EXAMPLE_SOURCE if s[1] != RIGHT])
    with pytest.warns(NoSourceDataWarning):
        empty = SourceIndex(mapping, no_right, config).neighbours(X_T, east, k=4)
    assert not empty.valid.any() and empty.round_size == 2
    nearest = SourceIndex(mapping, source, IndexConfig(merge="nearest"))
    assert nearest.neighbours(X_T, east, k=4).round_size == 1


def test_padding_when_the_source_is_small() -> None:
    index = SourceIndex(find_mapping(MC2D, MC3D), instances(MC2D, EXAMPLE_SOURCE))
    got = index.neighbours(np.repeat(X_T, 3, axis=0), MC3D.action_index("north"), k=20)
    assert got.states.shape == (3, 20, 4) and got.rewards.shape == (3, 20)
    assert got.valid.sum(axis=1).tolist() == [6, 6, 6]  # 3 Right tuples x 2 alternatives
    assert not got.valid[:, 6:].any()


# --- nothing Mountain-Car-specific: made-up tasks against brute force -----------


def made_up_tasks() -> tuple[TaskSpec, TaskSpec]:
    def task(tid: str, variables: tuple[Variable, ...], actions: tuple[str, ...]) -> TaskSpec:
        return TaskSpec(
            id=tid,
            gym_id=f"test/{tid}",
            variables=variables,
            actions=tuple(Action(a) for a in actions),
            max_episode_steps=100,
            reward_range=(-1.0, -1.0),
        )

    source = task(
        "pendulum",
        (Variable("theta", -3.0, 3.0), Variable("omega", -8.0, 8.0), Variable("torque", 0.0, 1.0)),
        ("ccw", "idle", "cw", "brake"),
    )
    target = task(
        "double",
        (Variable("alpha", -3.0, 3.0), Variable("beta", -3.0, 3.0), Variable("spin", -8.0, 8.0)),
        ("spin_up", "coast"),
    )
    return source, target


MADE_UP = {
    "source_task": "pendulum",
    "target_task": "double",
    "actions": {"spin_up": "cw", "coast": "idle"},
    "state_alternatives": [{"alpha": "theta"}, {"spin": "omega", "beta": "theta"}],
}


def brute_force(src: SourceInstances, mapping, xs: np.ndarray, action: int, k: int, merge: str):
    """Every candidate's distance, sorted (`nearest`) or in rounds (`pairs`); translated the obvious way."""
    span_s = src.task.high - src.task.low
    out = []
    for x in xs:
        candidates: list[tuple[int, float, int, int]] = []
        for j, alt in enumerate(mapping.alternatives):
            mine = []
            for r in np.flatnonzero(src.action == mapping.source_action(action, j)):
                diff = (x[alt.target_columns] - src.state[r, alt.source_columns]) / span_s[alt.source_columns]
                mine.append((float(np.sqrt((diff**2).sum())), j, int(r)))
            # pairs: round i holds every alternative's i-th nearest, nearest first within the round.
            candidates += [(i if merge == "pairs" else 0, *c) for i, c in enumerate(sorted(mine))]
        chosen = sorted(candidates)[:k]
        rows = []
        for _, _, j, row in chosen:
            alt = mapping.alternatives[j]
            s, s2 = x.copy(), x.copy()
            s[alt.target_columns] = src.state[row, alt.source_columns]
            s2[alt.target_columns] = src.next_state[row, alt.source_columns]
            rows.append((s, s2, src.reward[row], src.terminated[row]))
        out.append(rows)
    return out


OWN_ACTIONS = {  # the second alternative has an action table of its own
    **MADE_UP,
    "state_alternatives": [
        {"alpha": "theta"},
        {"spin": "omega", "beta": "theta", "actions": {"spin_up": "ccw", "coast": "brake"}},
    ],
}


@pytest.mark.parametrize(
    ("merge", "table"), [("pairs", MADE_UP), ("nearest", MADE_UP), ("pairs", OWN_ACTIONS)]
)
def test_made_up_tasks_match_brute_force(merge: str, table: dict) -> None:
    source, target = made_up_tasks()
    mapping = parse_mapping(table, source, target, "made-up")
    rng = np.random.default_rng(0)
    n = 300
    state = rng.uniform(source.low, source.high, (n, 3))
    src = SourceInstances(
        source,
        state,
        rng.integers(0, 4, n),
        rng.normal(size=n),
        state + rng.normal(scale=0.1, size=(n, 3)),
        rng.random(n) < 0.2,
    )
    index = SourceIndex(mapping, src, IndexConfig(merge=merge))
    xs = rng.uniform(target.low, target.high, (7, 3))
    for action in range(target.n_actions):
        got = index.neighbours(xs, action, k=9)
        want = brute_force(src, mapping, xs, action, 9, merge)
        assert got.valid.all()
        for i, rows in enumerate(want):
            np.testing.assert_allclose(got.states[i], [r[0] for r in rows])
            np.testing.assert_allclose(got.next_states[i], [r[1] for r in rows])
            np.testing.assert_allclose(got.rewards[i], [r[2] for r in rows])
            assert got.terminated[i].tolist() == [bool(r[3]) for r in rows]
    # Two alternatives on different source columns, two source actions asked each: four trees.
    assert index.stats.trees_built == 4


# --- laziness and no copies --------------------------------------------------------


def big_source(n: int = 2000) -> SourceInstances:
    rng = np.random.default_rng(1)
    state = rng.uniform(MC2D.low, MC2D.high, (n, 2))
    return SourceInstances(
        MC2D, state, rng.integers(0, 3, n), -np.ones(n), state + 0.01, np.zeros(n, dtype=bool)
    )


def test_nothing_is_built_or_translated_before_asked() -> None:
    src = big_source()
    index = SourceIndex(find_mapping(MC2D, MC3D), src)
    assert index.stats.trees_built == 0 and index.stats.instances_translated == 0
    assert index.instances.state is src.state  # held, not copied
    source: InstanceSource = index
    got = source.neighbours(np.zeros((5, 4)), MC3D.action_index("east"), 20)
    stats = index.stats
    # One source action asked; both alternatives map onto (x, x_dot): one tree, of that action only.
    assert stats.trees_built == 1
    assert stats.indexed_points == int((src.action == RIGHT).sum())
    assert stats.instances_translated == 5 * 20 == int(got.valid.sum())
    index.neighbours(np.zeros((1, 4)), MC3D.action_index("north"), 20)  # same source action
    assert index.stats.trees_built == 1
    index.warm()
    assert index.stats.trees_built == 3 and index.stats.indexed_points == len(src.action)


def test_k_one_and_empty_query() -> None:
    index = SourceIndex(find_mapping(MC2D, MC3D), big_source())
    one = index.neighbours(np.zeros((2, 4)), 0, k=1)
    assert one.states.shape == (2, 1, 4) and one.valid.all()
    none = index.neighbours(np.zeros((0, 4)), 0, k=3)
    assert none.states.shape == (0, 3, 4)


# --- bad input -------------------------------------------------------------------


def test_source_missing_a_mapped_action_warns_once() -> None:
    src = instances(MC2D, [r for r in EXAMPLE_SOURCE if r[1] == RIGHT])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        index = SourceIndex(find_mapping(MC2D, MC3D), src)
        for _ in range(3):
            west = index.neighbours(X_T, MC3D.action_index("west"), 20)
            east = index.neighbours(X_T, MC3D.action_index("east"), 20)
    messages = [str(w.message) for w in caught if issubclass(w.category, NoSourceDataWarning)]
    assert len(messages) == 2  # left and neutral, once each
    assert any("'left': target action(s) west, south get no source help" in m for m in messages)
    assert isinstance(west, Neighbours) and not west.valid.any()
    assert east.valid.any()


def test_empty_source() -> None:
    with pytest.raises(ValueError, match="holds no instances"):
        SourceIndex(find_mapping(MC2D, MC3D), big_source(0))


def test_source_of_another_task() -> None:
    src = instances(get_spec("mc2d-highpower"), EXAMPLE_SOURCE)
    with pytest.raises(
        ValueError, match=r"holds task 'mc2d-highpower', but mapping .* source task 'mc2d-standard'"
    ):
        SourceIndex(find_mapping(MC2D, MC3D), src)


def test_bad_instances_and_queries() -> None:
    with pytest.raises(ValueError, match=r"state has shape \(2, 3\), expected \(2, 2\)"):
        SourceInstances(
            MC2D, np.zeros((2, 3)), np.zeros(2, int), np.zeros(2), np.zeros((2, 2)), np.zeros(2, bool)
        )
    with pytest.raises(ValueError, match=r"action indices span 0\.\.3"):
        SourceInstances(
            MC2D, np.zeros((2, 2)), np.array([0, 3]), np.zeros(2), np.zeros((2, 2)), np.zeros(2, bool)
        )
    with pytest.raises(ValueError, match="integer action indices"):
        SourceInstances(
            MC2D, np.zeros((1, 2)), np.array([0.5]), np.zeros(1), np.zeros((1, 2)), np.zeros(1, bool)
        )
    index = SourceIndex(find_mapping(MC2D, MC3D), big_source())
    with pytest.raises(ValueError, match=r"xs must have shape \(m, 4\)"):
        index.neighbours(np.zeros((3, 2)), 0, 5)
    with pytest.raises(ValueError, match="target action 5 out of range"):
        index.neighbours(np.zeros((3, 4)), 5, 5)
    with pytest.raises(ValueError, match="unknown merge"):
        IndexConfig(merge="zip")
    # `--merge` lists the choices without importing SciPy: the same ones, the default first.
    assert cli_args.MERGES == tuple(MERGES) == (IndexConfig().merge, "nearest", "whole-pairs")


@pytest.mark.parametrize(("y", "as_recorded", "at_target_goal"), [(-0.5, True, False), (0.55, True, True)])
def test_terminal_flags(y: float, as_recorded: bool, at_target_goal: bool) -> None:
    """A source goal x >= 0.5 is an mc3d goal only where the held y is past 0.5 too (`target-goal`)."""
    src = instances(MC2D, [([0.49, 0.02], RIGHT, -1.0, [0.51, 0.021], True)])
    x_t = np.array([[0.49, 0.02, y, 0.0]])
    east = MC3D.action_index("east")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoSourceDataWarning)
        recorded = SourceIndex(find_mapping(MC2D, MC3D), src).neighbours(x_t, east, 1)
        goal = SourceIndex(find_mapping(MC2D, MC3D), src, IndexConfig(terminal="target-goal"))
    got = goal.neighbours(x_t, east, 1)
    np.testing.assert_allclose(got.next_states[0, 0], [0.51, 0.021, y, 0.0])
    assert recorded.terminated[0, 0] == as_recorded
    assert got.terminated[0, 0] == at_target_goal


def test_actions_sharing_a_source_action_get_the_same_answer_at_one_state() -> None:
    index = SourceIndex(find_mapping(MC2D, MC3D), big_source())
    x, other = np.array([[-0.5, 0.01, 0.2, -0.02]]), np.array([[0.3, -0.03, -0.9, 0.05]])
    east = index.neighbours(x, MC3D.action_index("east"), 20)
    north = index.neighbours(x, MC3D.action_index("north"), 20)  # both map onto Right: reused
    assert north is east
    assert index.stats.instances_translated == 2 * 20
    moved = index.neighbours(other, MC3D.action_index("north"), 20)
    fresh = SourceIndex(find_mapping(MC2D, MC3D), big_source()).neighbours(
        other, MC3D.action_index("north"), 20
    )
    np.testing.assert_array_equal(moved.states, fresh.states)
    np.testing.assert_array_equal(moved.next_states, fresh.next_states)
    assert not np.array_equal(moved.states, east.states)
    west = index.neighbours(x, MC3D.action_index("west"), 20)  # another source action: its own answer
    assert west is not east and not np.array_equal(west.states, east.states)


def test_table_1_cannot_tell_east_from_north_until_own_data_do() -> None:
    # East and North both map onto Right under the same two alternatives (West and South onto Left),
    # so a row filled from the source alone is the same for both: Q ties exactly, and the learner,
    # whose ties go to the lowest index, pushes in x (East, West) only. Own data break the tie.
    source = SourceIndex(find_mapping(MC2D, MC3D), big_source(3000))
    options = {"grid_points": 3}
    agent = make_agent("fitted-rmax", MC3D, 0, options, source)
    assert isinstance(agent, FittedRMaxAgent)
    east, north, west, south = (MC3D.action_index(a) for a in ("east", "north", "west", "south"))
    m = agent.model
    assert m.rows.qknown.all() and (m.row_stats.nsrc > 0).all()
    q = agent.C + m.rows.pself * agent.V[:, None]
    np.testing.assert_array_equal(q[:, east], q[:, north])
    np.testing.assert_array_equal(q[:, west], q[:, south])
    assert not np.array_equal(q[:, east], q[:, west])
    s = MC3D.unscale(m.grid.states[40])  # the middle grid point
    at_s = m.evaluate(s, agent.V)
    assert at_s[east] == at_s[north] and at_s[west] == at_s[south]
    assert agent.act(s) not in (north, south)
    # One own North instance at s, moving y: North's row there is its own now, East's still the source's.
    agent.observe(Transition(s, north, -1.0, s + np.array([0.0, 0.0, 0.02, 0.001]), False, False))
    at_s = m.evaluate(s, agent.V)
    assert at_s[east] != at_s[north]
