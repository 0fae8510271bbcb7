"""`SpecObservation`: an environment's observations as its task's float64 states, within their ranges."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pipeline.tasks.spec import TaskSpec


def fits(env: gym.Env[Any, Any], spec: TaskSpec) -> bool:
    """Whether `env` already observes `spec`'s states: a float64 Box of exactly its ranges."""
    space = env.observation_space
    return (
        isinstance(space, spaces.Box)
        and space.dtype == np.float64
        and space.shape == (spec.n_dims,)
        and np.array_equal(space.low, spec.low)
        and np.array_equal(space.high, spec.high)
    )


def check_spaces(env: gym.Env[Any, Any], spec: TaskSpec) -> str:
    """What makes `env` not an environment of `spec` ('' if nothing): its spaces' shapes."""
    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, spaces.Box) or obs.shape != (spec.n_dims,):
        return (
            f"task {spec.id}: {spec.gym_id}'s observation space is {obs}, but the task has "
            f"{spec.n_dims} variables ({', '.join(spec.variable_names)}): a Box of that many components"
        )
    if not isinstance(act, spaces.Discrete) or int(act.n) != spec.n_actions or int(act.start) != 0:
        return (
            f"task {spec.id}: {spec.gym_id}'s action space is {act}, but the task has "
            f"{spec.n_actions} actions ({', '.join(spec.action_names)}): Discrete({spec.n_actions})"
        )
    return ""


class SpecObservation(gym.ObservationWrapper[np.ndarray, Any, Any]):
    """Observations as float64 vectors clipped to the task's variable ranges.

    A float32 observation on a bound the task states in float64 (MountainCar-v0's -1.2) lies just
    outside it; a value a task file's range leaves out (a velocity Gymnasium does not bound) would
    be refused by `verify`. Both are clipped to the range; a clip larger than float32 rounding
    warns once per environment, naming the variable, so that a range too narrow is seen.
    """

    def __init__(self, env: gym.Env[Any, Any], spec: TaskSpec) -> None:
        super().__init__(env)
        self.spec_low, self.spec_high = spec.low, spec.high
        self.task_id, self.names = spec.id, spec.variable_names
        self.observation_space = spaces.Box(spec.low, spec.high, dtype=np.float64)
        self.warned = False

    def observation(self, observation: Any) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float64).reshape(-1)
        clipped = np.minimum(np.maximum(obs, self.spec_low), self.spec_high)
        if not self.warned:
            slack = np.abs(clipped - obs) > 1e-6 * np.maximum(1.0, np.abs(clipped))
            if slack.any():
                i = int(np.argmax(slack))
                self.warned = True
                warnings.warn(
                    f"task {self.task_id}: observation {self.names[i]} = {obs[i]:g} is outside its range "
                    f"[{self.spec_low[i]:g}, {self.spec_high[i]:g}] and is clipped to it (this is said "
                    "once); widen the range in the task file if the task goes there",
                    stacklevel=2,
                )
        return clipped
