"""Gymnasium environments for the generalized Mountain Car tasks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pipeline.tasks.physics import GRAVITY, POSITION_MAX, POSITION_MIN, SPEED_MAX, step_dynamics, step_one
from pipeline.tasks.spec import Action, TaskSpec, Variable

_START = -math.pi / 6


def _position(name: str) -> Variable:
    return Variable(name, POSITION_MIN, POSITION_MAX, "position")


def _velocity(name: str) -> Variable:
    return Variable(name, -SPEED_MAX, SPEED_MAX, "position/step")


@dataclass(frozen=True)
class Physics:
    """How one Mountain Car task moves: what its `TaskSpec` does not say, because no learner may know it."""

    force: float
    """Acceleration of one push (velocity change per step)."""
    pushes: tuple[tuple[float, ...], ...]
    """The push of each action on each spatial dimension, in action order."""
    walls: str = "left"
    """Which walls stop a dimension's velocity: `left` (2D) or `both` (3D)."""
    gravity: float = GRAVITY
    """Gravity coefficient g in `v += -g cos(3p)` (the paper's 0.025 is an erratum)."""
    start: tuple[float, ...] = (_START, 0.0)
    """Unperturbed start state, in observation order."""
    start_noise: float = 0.005
    """Half-width of the uniform perturbation of every position at task initialization."""
    reward: float = -1.0
    """Reward of every step."""


_PUSHES_2D = ((-1.0,), (0.0,), (1.0,))


def _spec_2d(task_id: str, gym_id: str, goal: bool, description: str) -> TaskSpec:
    return TaskSpec(
        id=task_id,
        gym_id=gym_id,
        variables=(_position("x"), _velocity("x_dot")),
        actions=(Action("left"), Action("neutral"), Action("right")),
        max_episode_steps=500,
        reward_range=(-1.0, -1.0),
        goal=(("x", 0.5),) if goal else None,
        family="mountain-car",
        description=description,
    )


SPECS: dict[str, TaskSpec] = {
    spec.id: spec
    for spec in (
        _spec_2d(
            "mc2d-standard",
            "timbrel/MountainCar2D-Standard-v0",
            True,
            "2D Mountain Car, the paper's Standard 2D task",
        ),
        _spec_2d(
            "mc2d-nogoal",
            "timbrel/MountainCar2D-NoGoal-v0",
            False,
            "2D Mountain Car without a goal: every episode lasts 500 steps",
        ),
        _spec_2d(
            "mc2d-highpower",
            "timbrel/MountainCar2D-HighPower-v0",
            True,
            "2D Mountain Car with a motor over twice as strong",
        ),
        TaskSpec(
            id="mc3d",
            gym_id="timbrel/MountainCar3D-v0",
            variables=(_position("x"), _velocity("x_dot"), _position("y"), _velocity("y_dot")),
            actions=(Action("neutral"), Action("west"), Action("east"), Action("south"), Action("north")),
            max_episode_steps=500,
            reward_range=(-1.0, -1.0),
            goal=(("x", 0.5), ("y", 0.5)),
            family="mountain-car",
            description="3D Mountain Car: the curve becomes a surface",
        ),
    )
}
"""The paper's four tasks by id."""

PHYSICS: dict[str, Physics] = {
    "mc2d-standard": Physics(0.0007, _PUSHES_2D),
    "mc2d-nogoal": Physics(0.0007, _PUSHES_2D),
    "mc2d-highpower": Physics(0.0015, _PUSHES_2D),
    "mc3d": Physics(
        0.0007,
        ((0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)),
        walls="both",
        start=(_START, 0.0, _START, 0.0),
    ),
}
"""Each task's physics, by task id."""


def next_states(task_id: str, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(n, d) next states the task's physics gives from `states` and `actions` (vectorized).

    Every position variable is followed by its velocity, as in the tasks' observations.
    """
    spec, physics = SPECS[task_id], PHYSICS[task_id]
    positions = np.array([i for i, v in enumerate(spec.variables) if v.unit == "position"], dtype=np.int64)
    velocities = positions + 1
    s = np.asarray(states, dtype=np.float64)
    push = np.array(physics.pushes, dtype=np.float64)[np.asarray(actions, dtype=np.int64)]
    p, v = step_dynamics(
        s[:, positions], s[:, velocities], push, physics.force, physics.gravity, physics.walls == "both"
    )
    out = np.empty_like(s)
    out[:, positions], out[:, velocities] = p, v
    return out


class MountainCarEnv(gym.Env[np.ndarray, np.int64]):
    """Generalized Mountain Car (Taylor, Jong & Stone 2008), in 2D or 3D.

    ## Description
    An underpowered car in a valley must rock back and forth to reach the goal.
    In 3D the valley is the surface `sin(3x) + sin(3y)` and the goal the
    north-east corner.

    ## Observation Space
    A float64 `Box`, in the order of `spec.variables`:

    | Num | Variable | Min   | Max  | Unit          |
    |-----|----------|-------|------|---------------|
    | 0   | x        | -1.2  | 0.6  | position      |
    | 1   | x_dot    | -0.07 | 0.07 | position/step |
    | 2   | y (3D)   | -1.2  | 0.6  | position      |
    | 3   | y_dot(3D)| -0.07 | 0.07 | position/step |

    ## Action Space
    `Discrete(3)` in 2D: left, neutral, right. `Discrete(5)` in 3D: neutral,
    west (x_dot-), east (x_dot+), south (y_dot-), north (y_dot+).

    ## Transition Dynamics
    Per spatial dimension `v += force * push - 0.0025 cos(3p)`, `v` clipped to
    [-0.07, 0.07], `p += v`, `p` clipped to [-1.2, 0.6]; the left wall (2D) or
    both walls (3D) stop the velocity. The paper prints gravity as 0.025: an
    erratum, every public implementation uses 0.0025 (`pipeline.tasks.physics`).

    ## Reward
    -1 every step.

    ## Starting State
    x = -pi/6 (and y = -pi/6 in 3D), at rest. Each position is perturbed by a
    uniform number in [-0.005, 0.005] drawn from `np_random` when the task is
    initialized (`reset(seed=...)`), not per episode: every later `reset()` of
    the same trial starts from the same state. `reset(options={"state": s})`
    starts from the exact state `s`.

    ## Episode End
    Terminated when every goal variable reaches its threshold (x >= 0.5, and
    y >= 0.5 in 3D; never for `mc2d-nogoal`). Truncated after 500 steps by the
    registration's `max_episode_steps`.

    ## Arguments
    `task_id`: one of `mc2d-standard`, `mc2d-nogoal`, `mc2d-highpower`, `mc3d`.

    >>> import pipeline
    >>> env = pipeline.tasks.make("mc2d-standard", seed=0)
    >>> obs, info = env.reset()
    >>> [round(float(v), 3) for v in obs]  # -pi/6 perturbed by the seed's draw
    [-0.522, 0.0]
    >>> obs, reward, terminated, truncated, info = env.step(2)  # push right
    >>> reward, terminated, truncated
    (-1.0, False, False)
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium declares it so)

    def __init__(self, task_id: str = "mc2d-standard") -> None:
        if task_id not in SPECS:
            raise ValueError(f"unknown task {task_id!r}; choose one of {', '.join(SPECS)}")
        self.task: TaskSpec = SPECS[task_id]
        self.physics: Physics = PHYSICS[task_id]
        spec = self.task
        self.observation_space = spaces.Box(spec.low, spec.high, dtype=np.float64)
        self.action_space = spaces.Discrete(spec.n_actions)
        self._positions = np.array([i for i, v in enumerate(spec.variables) if v.unit == "position"])
        self._velocities = self._positions + 1
        self._dims = list(zip(self._positions.tolist(), self._velocities.tolist(), strict=True))
        self._push_of = [tuple(float(p) for p in push) for push in self.physics.pushes]
        self._goal = None if spec.goal is None else [(spec.index(n), float(t)) for n, t in spec.goal]
        self._start: np.ndarray | None = None
        self._state = np.array(self.physics.start, dtype=np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or self._start is None:
            start = np.array(self.physics.start, dtype=np.float64)
            noise = self.np_random.uniform(
                -self.physics.start_noise, self.physics.start_noise, len(self._positions)
            )
            start[self._positions] += noise
            self._start = start
        if options and "state" in options:
            self._state = self.validate_state(options["state"])
        else:
            self._state = self._start.copy()
        return self._state.copy(), {}

    def validate_state(self, state: Any) -> np.ndarray:
        """A state as a float64 vector, or a `ValueError` naming the bad variable."""
        arr = np.asarray(state, dtype=np.float64).reshape(-1)
        names = self.task.variable_names
        if arr.shape != (len(names),):
            raise ValueError(
                f"{self.task.id}: a state has {len(names)} values ({', '.join(names)}), got {arr.size}"
            )
        for value, var in zip(arr, self.task.variables, strict=True):
            if not np.isfinite(value):
                raise ValueError(
                    f"{self.task.id}: state variable {var.name!r} is {value}, not a finite number"
                )
            if not var.low <= value <= var.high:
                raise ValueError(
                    f"{self.task.id}: state variable {var.name!r} = {value} is outside its range "
                    f"[{var.low}, {var.high}]"
                )
        return arr

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < self.task.n_actions:
            raise ValueError(f"{self.task.id}: action {action!r} is not in 0..{self.task.n_actions - 1}")
        state, right_wall, physics = self._state.copy(), self.physics.walls == "both", self.physics
        for d, (ip, iv) in enumerate(self._dims):
            state[ip], state[iv] = step_one(
                float(state[ip]), float(state[iv]), self._push_of[a][d], physics.force, physics.gravity,
                right_wall,
            )  # fmt: skip
        self._state = state
        terminated = self.reached_goal(state)
        return state.copy(), physics.reward, terminated, False, {}

    def reached_goal(self, state: np.ndarray) -> bool:
        """True when `state` satisfies every goal condition of the task."""
        if self._goal is None:
            return False
        return all(state[i] >= threshold for i, threshold in self._goal)
