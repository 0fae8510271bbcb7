"""The negative-transfer guard: a no-goal source freezes the paper's TIMBREL and not the guarded one,
a helpful source keeps its head start, the seed decides everything, the switch is recorded."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.agents.fitted_rmax.guard import GUARDS, drop_goal_contradictions
from pipeline.core.instances import Neighbours
from pipeline.core.loop import EpisodeResult, run_trial
from pipeline.tasks import mountain_car
from pipeline.transfer import SourceIndex, SourceInstances
from pipeline.transfer.mapping import parse_mapping

TARGET = tasks.get_spec("mc2d-standard")


def physics_source(task_id: str, n: int = 3000) -> SourceInstances:
    """n one-step transitions of `task_id` from uniform random states and actions."""
    spec = tasks.get_spec(task_id)
    rng = np.random.default_rng(1)
    s = rng.uniform(spec.low, spec.high, (n, 2))
    a = rng.integers(0, spec.n_actions, n)
    nxt = mountain_car.next_states(task_id, s, a)
    return SourceInstances(spec, s, a, -np.ones(n), nxt, spec.at_goal(nxt))


def index(task_id: str) -> SourceIndex:
    """The source's index into mc2d-standard, variable for variable and action for action."""
    src = physics_source(task_id)
    data = {
        "source_task": task_id,
        "target_task": TARGET.id,
        "actions": {a: a for a in TARGET.action_names},
        "state_alternatives": [{"x": "x", "x_dot": "x_dot"}],
    }
    return SourceIndex(parse_mapping(data, src.task, TARGET, "test"), src)


def run(
    guard: str, source: str | None, episodes: int, seed: int = 0
) -> tuple[list[EpisodeResult], FittedRMaxAgent]:
    agent = make_agent(
        "fitted-rmax", TARGET, seed, {"transfer_guard": guard}, index(source) if source else None
    )
    assert isinstance(agent, FittedRMaxAgent)
    env = tasks.make(TARGET.id, seed=seed)
    return list(run_trial(env, agent, episodes, seed, [])), agent


def test_a_no_goal_source_freezes_the_papers_timbrel_but_not_the_guarded_one() -> None:
    frozen, agent = run("none", "mc2d-nogoal", 3)
    assert [r.steps for r in frozen] == [500, 500, 500] and not any(r.success for r in frozen)
    assert agent.guard_note() is None and not any(k.startswith("guard") for k in frozen[-1].stats)
    # The default guard: the values sink to the floor at the first step, so the source goes off there.
    guarded, agent = run("on", "mc2d-nogoal", 3)
    assert any(r.success for r in guarded)
    assert guarded[0].stats["guard_source_off"] == 1.0 and guarded[-1].stats["source_rows"] == 0
    assert agent.model.source is None
    note = agent.guard_note()
    assert note is not None and "switched the source off in episode 1, step 0" in note
    assert "transfer_guard=none" in note


def test_the_goal_part_drops_what_contradicts_the_targets_goal_and_keeps_the_rest() -> None:
    results, agent = run("goal", "mc2d-nogoal", 3)
    assert all(r.success for r in results)
    last = results[-1].stats
    assert last["guard_dropped"] > 0 and 0 < last["guard_dropped_share"] < 1
    assert last["source_rows"] > 0 and last["guard_source_off"] == 0.0
    note = agent.guard_note()
    assert note is not None and "dropped" in note


def test_ties_at_the_floor_alone_do_not_unfreeze_it_but_follow_the_seed() -> None:
    first, _ = run("tie", "mc2d-nogoal", 2, seed=3)
    again, _ = run("tie", "mc2d-nogoal", 2, seed=3)
    assert first[-1].stats["guard_ties"] > 0 and not any(r.success for r in first)
    assert [r.stats for r in first] == [r.stats for r in again]
    assert [r.steps for r in first] == [r.steps for r in again]


def test_a_helpful_source_keeps_its_head_start() -> None:
    alone, _ = run("on", None, 2)
    paper, _ = run("none", "mc2d-standard", 2)
    guarded, agent = run("on", "mc2d-standard", 2)
    assert alone[0].steps > paper[0].steps  # the source helps the first episode...
    assert guarded[0].steps <= paper[0].steps + 5  # ...and still does with the guard
    assert guarded[-1].stats["guard_source_off"] == 0.0 and agent.guard_note() is None


def test_the_same_seed_gives_the_same_guarded_run() -> None:
    a, _ = run("all", "mc2d-nogoal", 2, seed=5)
    b, _ = run("all", "mc2d-nogoal", 2, seed=5)
    assert [(r.steps, r.stats) for r in a] == [(r.steps, r.stats) for r in b]


def test_dropping_keeps_order_and_padding() -> None:
    goal_x = dict(TARGET.goal or ())["x"]
    xs = np.array([[goal_x - 0.02, 0.0]])
    starts = np.repeat(xs[:, None, :], 4, axis=1)
    moves = np.array([0.05, -0.01, 0.03, -0.02])  # the first and third reach the goal from xs
    nxt = starts.copy()
    nxt[0, :, 0] += moves
    term = np.array([[False, False, True, False]])  # the third ends its episode: it agrees
    nb = Neighbours(starts, nxt, -np.arange(4.0)[None, :], term, np.ones((1, 4), bool))
    kept, dropped = drop_goal_contradictions(TARGET, xs, nb)
    assert dropped.tolist() == [1]
    assert kept.valid.tolist() == [[True, True, True, False]]
    assert kept.rewards[0, :3].tolist() == [-1.0, -2.0, -3.0]
    assert kept.terminated[0, :3].tolist() == [False, True, False]


def test_the_switch_is_a_config_field_with_clear_errors() -> None:
    assert FittedRMaxConfig().transfer_guard == "on" and set(GUARDS) >= {"on", "none"}
    assert FittedRMaxConfig(transfer_guard="none").to_dict()["transfer_guard"] == "none"
    with pytest.raises(ValueError, match="transfer_guard must be one of on, none"):
        FittedRMaxConfig(transfer_guard="maybe")
