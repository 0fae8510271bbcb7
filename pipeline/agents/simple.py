"""Agents with no learning: a uniform random policy and an energy-pumping bang-bang policy."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pipeline.agents.base import no_options, register_agent
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec


class RandomAgent:
    """Uniformly random actions from its own seeded generator."""

    name = "random"

    def __init__(self, task: TaskSpec, seed: int) -> None:
        self.task = task
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def act(self, state: np.ndarray) -> int:
        return int(self.rng.integers(self.task.n_actions))

    def observe(self, transition: Transition) -> None:
        pass

    def end_episode(self) -> dict[str, float]:
        return {}

    def params(self) -> dict[str, Any]:
        return {"seed": self.seed}

    def freeze(self) -> RandomAgent:
        """It learns nothing: with learning off it is itself (its actions still random)."""
        return self


class BangBangAgent:
    """Push each spatial dimension in the direction of its velocity (energy pumping).

    With several dimensions it alternates between them step by step. Actions
    are found from the task's pushes (its Mountain Car physics), not from their names.
    """

    name = "bang-bang"

    def __init__(self, task: TaskSpec, seed: int = 0) -> None:
        from pipeline.tasks.mountain_car import PHYSICS

        if task.family != "mountain-car" or task.id not in PHYSICS:
            raise ValueError(f"the bang-bang policy pumps a Mountain Car's energy; task {task.id} is none")
        self.task = task
        pushes = np.array(PHYSICS[task.id].pushes)
        self._velocity = [i for i, v in enumerate(task.variables) if v.unit == "position/step"]
        # For each dimension d: (action pushing d negative, action pushing d positive).
        self._actions = [
            (int(np.argmin(pushes[:, d])), int(np.argmax(pushes[:, d]))) for d in range(pushes.shape[1])
        ]
        self._t = 0

    def act(self, state: np.ndarray) -> int:
        d = self._t % len(self._actions)
        self._t += 1
        negative, positive = self._actions[d]
        return positive if state[self._velocity[d]] >= 0 else negative

    def observe(self, transition: Transition) -> None:
        pass

    def end_episode(self) -> dict[str, float]:
        self._t = 0
        return {}

    def params(self) -> dict[str, Any]:
        return {}

    def freeze(self) -> BangBangAgent:
        """A fixed policy: with learning off it is itself."""
        return self


@register_agent("random")
def _random(
    task: TaskSpec, seed: int, options: Mapping[str, Any] | None = None, source: InstanceSource | None = None
) -> RandomAgent:
    no_options("random", options, source)
    return RandomAgent(task, seed)


@register_agent("bang-bang")
def _bang_bang(
    task: TaskSpec, seed: int, options: Mapping[str, Any] | None = None, source: InstanceSource | None = None
) -> BangBangAgent:
    no_options("bang-bang", options, source)
    return BangBangAgent(task, seed)
