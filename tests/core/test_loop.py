"""The run loop (`pipeline.core.loop`) on a task and an agent of this file: order, seeding, results.

The task is a counter on a line: action 1 moves right, action 0 stays; it ends at the goal (x >= 3,
terminated) or after `limit` steps (truncated, by Gymnasium's `TimeLimit`, as registration does).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

from pipeline.core import EpisodeResult, Transition, run_episode, run_trial

Events = list[tuple[Any, ...]]


class Line(gym.Env[np.ndarray, np.int64]):
    """x in 0..3; `reset` logs the seed it was given."""

    observation_space = gym.spaces.Box(0.0, 3.0, (1,), np.float64)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, events: Events) -> None:
        self.events = events
        self.x = 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.events.append(("reset", seed))
        self.x = 0.0
        return np.array([self.x]), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.x += float(action)
        self.events.append(("step", action))
        return np.array([self.x]), -1.0, self.x >= 3.0, False, {}


def line(events: Events, limit: int = 10) -> gym.Env:
    return TimeLimit(Line(events), max_episode_steps=limit)


class Scripted:
    """Plays its actions in turn (then 0 for ever), logs every call, reports its episode count."""

    name = "scripted"

    def __init__(self, events: Events, actions: list[int]) -> None:
        self.events, self.actions, self.episodes = events, list(actions), 0

    def act(self, state: np.ndarray) -> int:
        self.events.append(("act", float(state[0])))
        return self.actions.pop(0) if self.actions else 0

    def observe(self, transition: Transition) -> None:
        self.events.append(("observe", float(transition.state[0]), float(transition.next_state[0])))

    def end_episode(self) -> dict[str, float]:
        self.episodes += 1
        self.events.append(("end_episode",))
        return {"episodes": float(self.episodes)}

    def params(self) -> dict[str, Any]:
        return {}


class Hook:
    """Logs what it sees under its own name."""

    def __init__(self, events: Events, name: str) -> None:
        self.events, self.name = events, name
        self.transitions: list[tuple[int, int, Transition]] = []
        self.results: list[EpisodeResult] = []

    def on_transition(self, episode: int, step: int, transition: Transition) -> None:
        self.events.append((self.name, "transition", episode, step))
        self.transitions.append((episode, step, transition))

    def on_episode_end(self, result: EpisodeResult, agent: object) -> None:
        self.events.append((self.name, "episode_end", result.episode))
        self.results.append(result)


def test_each_step_acts_steps_observes_then_calls_the_hooks_in_their_order() -> None:
    events: Events = []
    hooks = [Hook(events, "first"), Hook(events, "second")]
    run_episode(line(events), Scripted(events, [1, 1, 1]), 4, hooks, seed=5)
    assert events == [
        ("reset", 5),
        *[
            event
            for x in (0.0, 1.0, 2.0)
            for event in (
                ("act", x),
                ("step", 1),
                ("observe", x, x + 1),
                ("first", "transition", 4, int(x)),
                ("second", "transition", 4, int(x)),
            )
        ],
        ("end_episode",),  # the agent's statistics are in the result every hook sees
        ("first", "episode_end", 4),
        ("second", "episode_end", 4),
    ]


def test_an_episode_at_the_goal_is_terminated_and_its_result_adds_up() -> None:
    events: Events = []
    hook = Hook(events, "hook")
    result = run_episode(line(events), Scripted(events, [0, 1, 1, 1]), 0, [hook], seed=0)
    assert (result.episode, result.steps, result.ret, result.success) == (0, 4, -4.0, True)
    assert result.stats == {"episodes": 1.0} and result.seconds >= 0
    assert hook.results == [result]
    last = hook.transitions[-1][2]
    assert (last.terminated, last.truncated, last.reward, last.action) == (True, False, -1.0, 1)
    # Each transition starts where the one before ended.
    pairs = zip(hook.transitions, hook.transitions[1:], strict=False)
    assert all(np.array_equal(a[2].next_state, b[2].state) for a, b in pairs)


def test_an_episode_cut_by_the_time_limit_is_truncated_not_a_goal() -> None:
    events: Events = []
    hook = Hook(events, "hook")
    result = run_episode(line(events, limit=3), Scripted(events, []), 0, [hook])
    assert (result.steps, result.success) == (3, False)
    assert [(t.terminated, t.truncated) for _, _, t in hook.transitions] == [
        (False, False),
        (False, False),
        (False, True),
    ]


def test_a_trial_seeds_the_task_once_and_numbers_its_episodes_from_first_episode() -> None:
    events: Events = []
    hook = Hook(events, "hook")
    agent = Scripted(events, [1, 1, 1] * 3)
    results = list(run_trial(line(events), agent, episodes=3, seed=7, hooks=[hook], first_episode=10))
    assert [e for e in events if e[0] == "reset"] == [("reset", 7), ("reset", None), ("reset", None)]
    assert [r.episode for r in results] == [10, 11, 12] == [r.episode for r in hook.results]
    assert [r.stats["episodes"] for r in results] == [1.0, 2.0, 3.0]
    assert {episode for episode, _, _ in hook.transitions} == {10, 11, 12}
    assert [step for episode, step, _ in hook.transitions if episode == 11] == [0, 1, 2]


def test_a_trial_is_lazy_the_loop_runs_as_its_results_are_taken() -> None:
    events: Events = []
    trial = run_trial(line(events), Scripted(events, []), episodes=2, seed=0)
    assert events == []
    next(trial)
    assert events.count(("end_episode",)) == 1


def test_a_hook_that_raises_stops_the_episode_before_the_later_hooks() -> None:
    events: Events = []

    class Stop(Hook):
        def on_transition(self, episode: int, step: int, transition: Transition) -> None:
            raise KeyboardInterrupt

    later = Hook(events, "later")
    with pytest.raises(KeyboardInterrupt):
        run_episode(line(events), Scripted(events, [1]), 0, [Stop(events, "stop"), later])
    assert later.transitions == [] and ("observe", 0.0, 1.0) in events  # the agent had learnt already
