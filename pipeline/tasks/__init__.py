"""Tasks: `TaskSpec`s by id, and Gymnasium environments made from them.

The built-in tasks are the paper's four generalized Mountain Car tasks
(`pipeline.tasks.mountain_car`), registered with Gymnasium on import, and the families on
Gymnasium's classic-control environments (`pipeline.tasks.gymnasium_families`: gym-mountaincar,
cartpole, cartpole-long, acrobot, acrobot-light, acrobot-angles). A task of the user's own is a
task file (`load`, `pipeline.tasks.files`) or a Gymnasium id (`from_gymnasium`); wherever a task
is named by a string, a path ending in `.toml` is a task file.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np

from pipeline.core.loop import TASK_ATTRIBUTE
from pipeline.tasks import files, gymnasium_families, mountain_car
from pipeline.tasks.files import from_gymnasium, is_task_file, load
from pipeline.tasks.gymnasium_families import FAMILIES
from pipeline.tasks.mountain_car import MountainCarEnv
from pipeline.tasks.spec import Action, TaskSpec, Variable, check_spec
from pipeline.tasks.wrappers import SpecObservation, check_spaces, fits

SPECS: dict[str, TaskSpec] = {**mountain_car.SPECS, **gymnasium_families.SPECS}
"""Every built-in task by id: the paper's four, then the Gymnasium families'."""

__all__ = [
    "FAMILIES",
    "SPECS",
    "Action",
    "MountainCarEnv",
    "TaskSpec",
    "Variable",
    "as_registered",
    "check_spec",
    "from_gymnasium",
    "get_spec",
    "load",
    "make",
    "next_states",
    "register",
    "resolve",
]


def get_spec(task: str | os.PathLike[str] | TaskSpec) -> TaskSpec:
    """The `TaskSpec` of a built-in task id or of a task file (a path ending in .toml; a spec is
    returned as it is), or a `ValueError`: one line naming the file and key, or listing the ids."""
    if isinstance(task, TaskSpec):
        return task
    if is_task_file(task):
        return load(task)
    try:
        return SPECS[os.fspath(task)]
    except KeyError:
        raise ValueError(
            f"unknown task {os.fspath(task)!r}; choose one of {', '.join(SPECS)}, "
            "or pass a task file FILE.toml"
        ) from None


def as_registered(gym_id: str) -> TaskSpec | None:
    """The built-in task that is Gymnasium's `gym_id` as registered (no make arguments, no attributes:
    `cartpole`, not `cartpole-long`, for CartPole-v1), None if there is none."""
    return files.as_registered(gym_id)


def resolve(task: str | os.PathLike[str] | TaskSpec) -> TaskSpec:
    """A task's spec from itself, a built-in id or a task file's path (`get_spec`)."""
    return get_spec(task)


def register() -> None:
    """Register every built-in environment of ours under its Gymnasium id (idempotent)."""
    gymnasium_families.register()
    for spec in mountain_car.SPECS.values():
        if spec.gym_id not in gym.registry:
            gym.register(
                id=spec.gym_id,
                entry_point="pipeline.tasks.mountain_car:MountainCarEnv",
                kwargs={"task_id": spec.id},
                max_episode_steps=spec.max_episode_steps,
            )


def make(task: str | TaskSpec, seed: int | None = None) -> gym.Env[Any, Any]:
    """`gymnasium.make` a task by its spec, its built-in id or its task file.

    The spec's `make_kwargs` go to `gymnasium.make`, with its step limit; its `attributes` are then set
    on `env.unwrapped`, in order, and a built-in family recomputes what its environment derives from
    them (`FAMILIES[spec.family].derive`: CartPole's total mass, ...); an environment of the user's
    own must do so itself. Where the environment does not observe float64 states of exactly the
    task's ranges (Gymnasium's float32 spaces), `SpecObservation` casts and clips its observations.
    With a `seed`, the task is initialized from it at once (`reset(seed=seed)`): a Mountain Car task
    draws its start perturbation then, and every later `reset()` of this environment starts the same
    trial from the same state; a Gymnasium environment draws each start from the seeded generator.
    """
    spec = get_spec(task)
    try:
        env = gym.make(spec.gym_id, max_episode_steps=spec.max_episode_steps, **dict(spec.make_kwargs))
    except (gym.error.Error, ImportError, TypeError) as exc:
        line = str(exc).replace("\n", " ")
        raise ValueError(
            f"task {spec.id}: gymnasium.make({spec.gym_id!r}) failed ({type(exc).__name__}: {line})"
        ) from None
    for name, value in spec.attributes:
        setattr(env.unwrapped, name, value)
    family = FAMILIES.get(spec.family)
    if family is not None and family.derive is not None:
        family.derive(env.unwrapped, dict(spec.attributes))
    problem = check_spaces(env, spec)
    if problem:
        env.close()
        raise ValueError(problem)
    if not fits(env, spec):
        env = SpecObservation(env, spec)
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
