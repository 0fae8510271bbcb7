"""The instance-source path with a hand-made source: used only below threshold, capped, dropping out."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.core.agent import Transition
from pipeline.core.instances import Neighbours

SPEC = tasks.get_spec("mc2d-standard")
B = 0.2
OPTIONS = {"grid_points": 3, "breadth": B, "threshold": 1.0}


class StubSource:
    """k instances per query, each at a scaled distance that gives weight `w`, all pushing right
    (instance j by 0.01 * (j + 1)), answered in rounds of `round_size`."""

    def __init__(self, w: float, round_size: int = 1) -> None:
        self.offset = B * np.sqrt(-np.log(w)) * (SPEC.high - SPEC.low)[1]
        self.round_size = round_size
        self.calls: list[int] = []

    def neighbours(self, xs: np.ndarray, action: int, k: int) -> Neighbours:
        self.calls.append(len(xs))
        m = len(xs)
        states = np.repeat(xs[:, None, :], k, axis=1).copy()
        states[:, :, 1] += self.offset  # along velocity, in raw units
        nxt = states.copy()
        nxt[:, :, 0] += 0.01 * np.arange(1, k + 1)
        return Neighbours(
            states, nxt, np.full((m, k), -1.0), np.zeros((m, k), bool), np.ones((m, k), bool), self.round_size
        )


def _agent(source: StubSource) -> FittedRMaxAgent:
    agent = make_agent("fitted-rmax", SPEC, 0, OPTIONS, source)
    assert isinstance(agent, FittedRMaxAgent)
    return agent


def test_source_instances_fill_rows_up_to_the_threshold() -> None:
    source = StubSource(w=0.3)  # four instances reach 1.2 >= 1
    agent = _agent(source)
    stats = agent.model.stats()
    assert stats["known_fraction"] == 1.0
    assert np.all(agent.model.row_stats.nsrc == 4)
    assert stats["source_instances"] == 4 * 9 * 3
    assert source.calls == [9, 9, 9]  # one batched, lazy query per action, never repeated
    assert np.all(agent.V < 0)  # planned from the transferred model


def test_at_most_max_source_instances_are_used() -> None:
    agent = _agent(StubSource(w=0.01))  # 20 instances weigh 0.2 < 1: still unknown
    assert not agent.model.row_stats.known.any()
    assert agent.model.stats()["source_instances"] == 0
    capped = make_agent("fitted-rmax", SPEC, 0, {**OPTIONS, "max_source_instances": 3}, StubSource(w=0.3))
    assert isinstance(capped, FittedRMaxAgent)
    assert not capped.model.row_stats.known.any()


def test_source_instances_drop_out_as_own_data_arrive() -> None:
    source = StubSource(w=0.3)
    agent = _agent(source)
    x = agent.model.grid.states[4]  # the middle grid point
    raw = SPEC.unscale(x)
    own = Transition(raw, 2, -1.0, raw + np.array([0.001, 0.0]), False, False)
    agent.observe(own)  # weight 1 at x: own data reach the threshold alone
    assert agent.model.row_stats.nsrc[2, 4] == 0 and agent.model.row_stats.known[2, 4]
    assert agent.model.row_stats.nsrc[0, 4] == 4  # other actions still use the source
    # Other grid points: own weight below threshold, topped up with no more source instances than needed.
    own_w = agent.model.wsum[2]
    partial = (own_w > 0) & (own_w < 1)
    assert partial.any()
    used = agent.model.row_stats.nsrc[2][partial]
    assert np.all(own_w[partial] + 0.3 * used >= 1 - 1e-9)
    assert np.all(own_w[partial] + 0.3 * (used - 1) < 1)
    assert source.calls == [9, 9, 9]


def test_acting_asks_the_source_only_for_actions_short_of_the_threshold() -> None:
    source = StubSource(w=0.3)
    agent = _agent(source)
    raw = SPEC.unscale(agent.model.grid.states[4])
    agent.observe(Transition(raw, 2, -1.0, raw + np.array([0.001, 0.0]), False, False))
    source.calls.clear()
    q = agent.model.evaluate(raw, agent.V)  # action 2's own instance weighs 1 here: no source needed
    assert source.calls == [1, 1]  # actions 0 and 1 only
    assert np.all(q < 0)


def test_a_round_has_at_least_one_instance() -> None:
    one = np.ones((1, 1), bool)
    with pytest.raises(ValueError, match="round_size must be at least 1"):
        Neighbours(np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1)), ~one, one, 0)


def test_whole_rounds_of_source_instances() -> None:
    # Weight 0.4 each: one by one, three reach the threshold (1.2); in pairs, two pairs (1.6).
    assert np.all(_agent(StubSource(w=0.4)).model.row_stats.nsrc == 3)
    agent = _agent(StubSource(w=0.4, round_size=2))
    assert np.all(agent.model.row_stats.nsrc == 4)
    raw = SPEC.unscale(agent.model.grid.states[4])
    agent.observe(Transition(raw, 2, -1.0, raw + np.array([0.001, 0.0]), False, False))
    own_w, used = agent.model.wsum[2], agent.model.row_stats.nsrc[2]
    partial = (own_w > 0) & (own_w < 1)
    assert partial.any()
    assert np.all(used[partial] % 2 == 0)  # whole rounds only, the fewest that reach the threshold
    assert np.all(own_w[partial] + 0.4 * used[partial] >= 1 - 1e-9)
    assert np.all(own_w[partial] + 0.4 * (used[partial] - 2) < 1)
    # Acting adds the same rounds: at a grid point, Q at the state is the planner's Q of the row.
    m = agent.model
    for x in range(m.grid.size):
        q = m.evaluate(SPEC.unscale(m.grid.states[x]), agent.V)
        np.testing.assert_allclose(q, agent.C[x] + m.rows.pself[x] * agent.V[x], rtol=1e-9, atol=1e-9)


def test_a_source_taken_mid_run_gives_the_rows_of_an_agent_built_with_it() -> None:
    alone = make_agent("fitted-rmax", SPEC, 0, OPTIONS)
    assert isinstance(alone, FittedRMaxAgent) and alone.model.source is None
    built = _agent(StubSource(w=0.3))
    rng = np.random.default_rng(0)
    for _ in range(30):  # own instances near the middle: some rows reach the threshold alone
        raw = SPEC.unscale(rng.uniform(0.3, 0.7, 2))
        step = Transition(raw, int(rng.integers(3)), -1.0, raw + np.array([0.002, 0.0]), False, False)
        alone.observe(step)
        built.observe(step)
    assert not alone.model.row_stats.nsrc.any() and not alone.model.row_stats.known.all()
    late = StubSource(w=0.3)
    alone.take_source(late)
    a, b = alone.model.row_stats, built.model.row_stats
    np.testing.assert_array_equal(a.known, b.known)
    np.testing.assert_array_equal(a.nsrc, b.nsrc)
    assert a.nsrc.any() and (a.nsrc == 0).any()  # source where own weight is short only
    np.testing.assert_allclose(a.rew, b.rew, rtol=1e-12)
    np.testing.assert_allclose(a.pterm, b.pterm, rtol=1e-12)
    assert sum(late.calls) < 3 * 9  # rows own data already fill are never asked for
    assert alone.residual() <= alone.cfg.residual and np.all(alone.V < 0)
    np.testing.assert_allclose(alone.V, built.V, atol=1e-6)
    with pytest.raises(ValueError, match="already transfers"):
        alone.take_source(late)
