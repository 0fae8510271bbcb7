"""Tasks: `TaskSpec`s by id, and Gymnasium environments made from them.

The built-in tasks are the paper's four generalized Mountain Car tasks
(`pipeline.tasks.mountain_car`), registered with Gymnasium on import.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np

from pipeline.core.loop import TASK_ATTRIBUTE
from pipeline.tasks import mountain_car
from pipeline.tasks.mountain_car import MountainCarEnv
from pipeline.tasks.spec import Action, TaskSpec, Variable, check_spec

SPECS: dict[str, TaskSpec] = dict(mountain_car.SPECS)
"""Every built-in task by id."""

__all__ = [
    "SPECS",
    "Action",
    "MountainCarEnv",
    "TaskSpec",
    "Variable",
    "check_spec",
    "get_spec",
    "make",
    "next_states",
    "register",
    "resolve",
]


def get_spec(task: str | TaskSpec) -> TaskSpec:
    """The `TaskSpec` of a built-in task id (a spec as it is), or a `ValueError` listing the ids."""
    if isinstance(task, TaskSpec):
        return task
    try:
        return SPECS[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; choose one of {', '.join(SPECS)}") from None


def resolve(task: str | os.PathLike[str] | TaskSpec) -> TaskSpec:
    """A task's spec from itself or a built-in id, or a `ValueError` that lists the ids."""
    if isinstance(task, TaskSpec):
        return task
    return get_spec(os.fspath(task))


def register() -> None:
    """Register every built-in task of ours under its Gymnasium id (idempotent)."""
    for spec in mountain_car.SPECS.values():
        if spec.gym_id not in gym.registry:
            gym.register(
                id=spec.gym_id,
                entry_point="pipeline.tasks.mountain_car:MountainCarEnv",
                kwargs={"task_id": spec.id},
                max_episode_steps=spec.max_episode_steps,
            )


def make(task: str | TaskSpec, seed: int | None = None) -> gym.Env[Any, Any]:
    """`gymnasium.make` a task by its spec or its built-in id.

    The spec's `make_kwargs` go to `gymnasium.make`, with its step limit; its `attributes` are then set
    on `env.unwrapped`, in order. With a `seed`, the task is initialized from it at once
    (`reset(seed=seed)`): a Mountain Car task draws its start perturbation then, and every later
    `reset()` of this environment starts the same trial from the same state.
    """
    spec = get_spec(task)
    env = gym.make(spec.gym_id, max_episode_steps=spec.max_episode_steps, **dict(spec.make_kwargs))
    for name, value in spec.attributes:
        setattr(env.unwrapped, name, value)
    setattr(env, TASK_ATTRIBUTE, spec)  # how the loop judges an episode (`core.loop.success_rule`)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def next_states(spec: TaskSpec, states: np.ndarray, actions: np.ndarray) -> np.ndarray | None:
    """The next states a built-in task's own physics gives (to verify a dataset), None where unknown.

    Only a task exactly as built in is known: a task from elsewhere may follow physics that are not ours.
    """
    if spec.family == "mountain-car" and mountain_car.SPECS.get(spec.id) == spec:
        return mountain_car.next_states(spec.id, states, actions)
    return None


register()
