"""What every learner shares with the run loop: a `Transition` and the `Agent` protocol.

An agent acts and observes; the loop (`pipeline.core.loop`) owns the episode, the seeding and the hooks.
"""

from __future__ import annotations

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
