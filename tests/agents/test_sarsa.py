"""Sarsa(lambda)/CMAC: replacing traces, determinism, options, and that it learns."""

from __future__ import annotations

import numpy as np
import pytest

import pipeline
from pipeline.agents import Transition, make_agent
from pipeline.agents.sarsa import SarsaAgent, SarsaConfig, sarsa_update, trace_capacity
from pipeline.core.loop import run_trial
from pipeline.tasks import get_spec
from pipeline.tasks.mountain_car import PHYSICS


def _update(theta, trace, in_list, active, n, feats, action, target, clear=True, step=0.1, decay=0.5):
    return sarsa_update(
        theta, trace, in_list, active, n, 10, np.asarray(feats, dtype=np.int64), action, target, step,
        decay, 0.01, clear,
    )  # fmt: skip


def test_replacing_traces_set_to_one_not_accumulate() -> None:
    theta, trace = np.zeros(20), np.zeros(20)
    in_list, active = np.zeros(20, dtype=np.bool_), np.zeros(20, dtype=np.int64)
    n = _update(theta, trace, in_list, active, 0, [1, 3], 0, -1.0)
    n = _update(theta, trace, in_list, active, n, [1, 4], 0, -1.0)
    assert trace[1] == 1.0  # revisited: replaced, not 1 + 0.5
    assert trace[3] == 0.5  # decayed once by gamma * lambda
    assert trace[4] == 1.0
    assert n == 3 and sorted(active[:n]) == [1, 3, 4]
    # Visiting the same tile with action 1 clears action 0's trace there (flat index 10 + f).
    n = _update(theta, trace, in_list, active, n, [1, 5], 1, -1.0)
    assert trace[1] == 0.0 and trace[11] == 1.0 and trace[15] == 1.0
    assert trace[3] == 0.25


def test_traces_below_min_are_dropped_from_the_active_list() -> None:
    theta, trace = np.zeros(20), np.zeros(20)
    in_list, active = np.zeros(20, dtype=np.bool_), np.zeros(20, dtype=np.int64)
    n = _update(theta, trace, in_list, active, 0, [2], 0, -1.0)
    for _ in range(7):  # 0.5 ** 7 < 0.01
        n = _update(theta, trace, in_list, active, n, [7], 0, -1.0)
    assert trace[2] == 0.0 and not in_list[2]
    assert n == 1 and active[0] == 7
    assert trace_capacity(SarsaConfig(), 10**6) == 14 * (90 + 2)


def test_update_moves_traced_weights_by_the_td_error() -> None:
    theta, trace = np.zeros(20), np.zeros(20)
    in_list, active = np.zeros(20, dtype=np.bool_), np.zeros(20, dtype=np.int64)
    n = _update(theta, trace, in_list, active, 0, [1, 3], 0, -1.0)
    assert np.allclose(theta[[1, 3]], -0.1)  # step * (target - 0) * 1
    _update(theta, trace, in_list, active, n, [4], 0, -1.0)
    # delta = -1 - 0; tiles 1, 3 have trace 0.5 now.
    assert np.allclose(theta[[1, 3]], -0.1 - 0.05) and np.isclose(theta[4], -0.1)


def _rollout(seed: int, episodes: int = 3) -> tuple[list[int], np.ndarray]:
    spec = get_spec("mc2d-standard")
    env = pipeline.tasks.make(spec.id, seed=seed)
    agent = make_agent("sarsa", spec, seed)
    assert isinstance(agent, SarsaAgent)
    steps = [r.steps for r in run_trial(env, agent, episodes, seed=seed)]
    return steps, agent.theta.copy()


def test_same_seed_same_run_other_seed_other_run() -> None:
    steps_a, theta_a = _rollout(3)
    steps_b, theta_b = _rollout(3)
    assert steps_a == steps_b and np.array_equal(theta_a, theta_b)
    _, theta_c = _rollout(4)
    assert not np.array_equal(theta_a, theta_c)


def test_learns_mc2d_highpower_within_a_small_budget() -> None:
    spec = get_spec("mc2d-highpower")
    env = pipeline.tasks.make(spec.id, seed=0)
    agent = make_agent("sarsa", spec, 0)
    results = list(run_trial(env, agent, 60, seed=0))
    first = np.mean([r.steps for r in results[:5]])
    last = np.mean([r.steps for r in results[-10:]])
    assert all(r.success for r in results[-10:])
    assert last < 0.7 * first


def test_epsilon_decays_per_episode_and_params_report_the_config() -> None:
    spec = get_spec("mc2d-standard")
    agent = SarsaAgent(spec, 0)
    s = np.array(PHYSICS[spec.id].start)
    a = agent.act(s)
    agent.observe(Transition(s, a, -1.0, s, False, True))
    assert agent.end_episode() == {"epsilon": 0.1}
    assert agent.epsilon == pytest.approx(0.0999)
    assert agent.n_active == 0 and not agent.trace.any()
    p = agent.params()
    assert p["alpha"] == 0.5 and p["lam"] == 0.95 and p["n_tilings"] == 14 and p["seed"] == 0


def test_options_and_source_errors() -> None:
    spec = get_spec("mc3d")
    agent = make_agent("sarsa", spec, 0, {"tiles_per_dim": 4})
    assert isinstance(agent, SarsaAgent)
    assert agent.params()["tiles_per_dim"] == 4
    assert agent.theta.size == 5 * 14 * 5**4
    with pytest.raises(ValueError, match="no option alpah"):
        make_agent("sarsa", spec, 0, {"alpah": 0.1})
    with pytest.raises(ValueError, match="cannot use source instances"):
        make_agent("sarsa", spec, 0, None, source=object())  # type: ignore[arg-type]
