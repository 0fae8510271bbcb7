"""What every learner shares with the run loop: a `Transition` and the `Agent` protocol.

An agent acts and observes; the loop (`pipeline.core.loop`) owns the episode, the seeding and the hooks.
`freeze(agent)` is its greedy policy with learning off (`Freezable`; `Frozen` wraps a learner's greedy
choice), what `timbrel evaluate` runs: Fitted R-MAX acts greedily on its current model (no new
instances, no planning, no transfer guard), Sarsa with epsilon 0 and no updates, fixed policies as they are.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Transition:
    """One observed instance `(s, a, r, s')` with its episode-end flags."""

    state: np.ndarray
    action: int
    reward: float
    next_state: np.ndarray
    terminated: bool
    truncated: bool


class Agent(Protocol):
    """What the runner needs of a learner (or of a fixed policy)."""

    name: str

    def act(self, state: np.ndarray) -> int:
        """The action to take at `state` (the actual continuous state)."""
        ...

    def observe(self, transition: Transition) -> None:
        """Learn from one transition, right after it happened."""
        ...

    def end_episode(self) -> dict[str, float]:
        """Called after the last transition of an episode; returns per-episode statistics."""
        ...

    def params(self) -> dict[str, Any]:
        """The agent's parameters, JSON-serializable (stored in manifests and run folders)."""
        ...


class Freezable(Protocol):
    """An agent that can act with learning switched off (`freeze`)."""

    def freeze(self) -> Agent:
        """This agent's greedy policy with learning off: an `Agent` whose `act` is the action the agent's
        current estimates rank best (no exploration, ties to the lowest action index), whose `observe`
        learns nothing and whose episodes change nothing the agent has learnt. An agent that never learns
        (a fixed policy) may return itself."""
        ...


class Frozen:
    """A learner's greedy policy with learning off: `act` is `choose`, `observe` does nothing.

    `end_episode` reports nothing (a frozen policy has no learning to report), `params` are the learner's.
    The learner's own `act`, `observe` and `end_episode` are never called, so its model, values,
    exploration rate and random numbers stay as they were.
    """

    def __init__(self, learner: Agent, choose: Callable[[np.ndarray], int]) -> None:
        self.learner, self.choose = learner, choose
        self.name = learner.name

    def act(self, state: np.ndarray) -> int:
        return self.choose(state)

    def observe(self, transition: Transition) -> None:
        pass

    def end_episode(self) -> dict[str, float]:
        return {}

    def params(self) -> dict[str, Any]:
        return self.learner.params()


def freeze(agent: Agent) -> Agent:
    """`agent.freeze()` (see `Freezable`), or a `ValueError` for an agent that cannot act with learning
    off."""
    method = getattr(agent, "freeze", None)
    if method is None:
        raise ValueError(f"agent {agent.name!r} cannot act with learning off (it has no freeze())")
    frozen: Agent = method()
    return frozen
