"""The loop that runs an agent on a task: it owns the seeding, the hooks and the timing.

Hooks (a dataset recorder, a rerun logger, a progress bar) see every
transition and every episode end; the agent never sees them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import gymnasium as gym

from pipeline.core.agent import Agent, Transition

TASK_ATTRIBUTE = "timbrel_task"
"""The attribute of an environment `tasks.make` made that holds its `TaskSpec`."""


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode produced."""

    episode: int
    """Episode index, from 0."""
    steps: int
    """Number of transitions."""
    ret: float
    """Sum of rewards."""
    success: bool
    """True when the episode succeeded by its task's rule (`TaskSpec.success`): it terminated, for a
    task whose end is its goal (Mountain Car), or it lasted to the step limit (CartPole)."""
    seconds: float
    """Wall-clock time of the episode, learning included."""
    stats: dict[str, float] = field(default_factory=dict)
    """Whatever the agent reported at the end of the episode."""


class RunHook(Protocol):
    """Something that watches a run: called for every transition and every episode end."""

    def on_transition(self, episode: int, step: int, transition: Transition) -> None: ...

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None: ...


def success_rule(env: gym.Env) -> Callable[[bool, bool], bool]:
    """How an episode of `env` is judged: its task's rule where `tasks.make` made it, else `terminated`."""
    task = getattr(env, TASK_ATTRIBUTE, None)
    return task.succeeded if task is not None else lambda terminated, truncated: bool(terminated)


def run_episode(
    env: gym.Env, agent: Agent, episode: int, hooks: Sequence[RunHook] = (), seed: int | None = None
) -> EpisodeResult:
    """Run one episode to its end (termination or step limit) and return its result."""
    start = time.perf_counter()
    state, _ = env.reset(seed=seed)
    ret, steps, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        action = agent.act(state)
        next_state, reward, terminated, truncated, _ = env.step(action)
        transition = Transition(state, action, float(reward), next_state, bool(terminated), bool(truncated))
        agent.observe(transition)
        for hook in hooks:
            hook.on_transition(episode, steps, transition)
        ret += float(reward)
        steps += 1
        state = next_state
    stats = agent.end_episode()
    success = success_rule(env)(terminated, truncated)
    result = EpisodeResult(episode, steps, ret, success, time.perf_counter() - start, stats)
    for hook in hooks:
        hook.on_episode_end(result, agent)
    return result


def run_trial(
    env: gym.Env,
    agent: Agent,
    episodes: int,
    seed: int,
    hooks: Sequence[RunHook] = (),
    first_episode: int = 0,
) -> Iterator[EpisodeResult]:
    """Run `episodes` episodes of one trial; the task is initialized from `seed` once."""
    for i in range(episodes):
        episode = first_episode + i
        yield run_episode(env, agent, episode, hooks, seed=seed if i == 0 else None)
