"""The four generalized Mountain Car tasks, registered with Gymnasium on import."""

from __future__ import annotations

import gymnasium as gym

from pipeline.tasks.mountain_car import SPECS, MountainCarEnv
from pipeline.tasks.spec import Action, TaskSpec, Variable

__all__ = ["SPECS", "Action", "MountainCarEnv", "TaskSpec", "Variable", "get_spec", "make", "register"]


def get_spec(task_id: str) -> TaskSpec:
    """The `TaskSpec` of a short task id, or a `ValueError` listing the ids."""
    try:
        return SPECS[task_id]
    except KeyError:
        raise ValueError(f"unknown task {task_id!r}; choose one of {', '.join(SPECS)}") from None


def register() -> None:
    """Register every task under its Gymnasium id (idempotent)."""
    for spec in SPECS.values():
        if spec.gym_id not in gym.registry:
            gym.register(
                id=spec.gym_id,
                entry_point="pipeline.tasks.mountain_car:MountainCarEnv",
                kwargs={"task_id": spec.id},
                max_episode_steps=spec.max_episode_steps,
            )


def make(task_id: str, seed: int | None = None) -> gym.Env:
    """`gymnasium.make` a task by its short id.

    With a `seed`, the task is initialized from it at once (`reset(seed=seed)`):
    the start perturbation is drawn then, and every later `reset()` of this
    environment starts the same trial from the same state.
    """
    env = gym.make(get_spec(task_id).gym_id)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


register()
