"""The target's own experience for a mapping search: a learner run alone on the target for a few episodes."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.core.agent import Agent, Transition
from pipeline.core.loop import EpisodeResult, run_trial
from pipeline.tasks.spec import TaskSpec
from pipeline.transfer.source import SourceInstances


class Collect:
    """A run hook that keeps every transition in memory (to serve as in-memory instances)."""

    def __init__(self) -> None:
        self.transitions: list[Transition] = []
        self.ends: list[int] = []
        """How many transitions there were at the end of each episode."""

    def on_transition(self, episode: int, step: int, transition: Transition) -> None:
        self.transitions.append(transition)

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        self.ends.append(len(self.transitions))

    def first_episodes(self, task: TaskSpec, episodes: int) -> SourceInstances:
        """The transitions of the first `episodes` episodes."""
        n = self.ends[episodes - 1]
        part = Collect()
        part.transitions = self.transitions[:n]
        return part.instances(task, f"the first {episodes} episode(s) of {len(self.ends)} on {task.id}")

    def instances(self, task: TaskSpec, origin: str = "") -> SourceInstances:
        """Every transition so far as `SourceInstances` of `task`."""
        seen, d = self.transitions, task.n_dims
        return SourceInstances(
            task,
            np.array([t.state for t in seen], dtype=np.float64).reshape(len(seen), d),
            np.array([t.action for t in seen], dtype=np.int64),
            np.array([t.reward for t in seen], dtype=np.float64),
            np.array([t.next_state for t in seen], dtype=np.float64).reshape(len(seen), d),
            np.array([t.terminated for t in seen], dtype=bool),
            origin=origin or f"{len(seen)} in-memory {task.id} transitions",
        )


def learn_alone(
    task: TaskSpec,
    episodes: int,
    seed: int = 0,
    agent: str = "fitted-rmax",
    options: Mapping[str, Any] | None = None,
) -> SourceInstances:
    """Run `agent` on `task` without a source for `episodes` episodes; every instance it saw."""
    return run_alone(task, episodes, seed, agent, options).instances(
        task, f"{episodes} episode(s) of {agent} alone on {task.id} (seed {seed})"
    )


def run_alone(
    task: TaskSpec,
    episodes: int,
    seed: int = 0,
    agent: str = "fitted-rmax",
    options: Mapping[str, Any] | None = None,
) -> Collect:
    """Run `agent` on `task` without a source for `episodes` episodes; the hook that saw every step."""
    if episodes < 1:
        raise ValueError(f"the target needs at least one episode of its own, got {episodes}")
    env = tasks.make(task, seed=seed)
    learner = make_agent(agent, task, seed, options)
    hook = Collect()
    try:
        for _ in run_trial(env, learner, episodes, seed, hooks=(hook,)):
            pass
    finally:
        env.close()
    return hook
