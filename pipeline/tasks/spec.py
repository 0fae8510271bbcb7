"""`TaskSpec`: the one place the facts of a task live.

Datasets, mappings, agents and replay all read variable names, ranges, actions
and physics from here; nothing relies on a variable's position in the state
vector except through `TaskSpec.index`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Variable:
    """One state variable: its name, its range and its unit."""

    name: str
    low: float
    high: float
    unit: str = ""

    @property
    def span(self) -> float:
        """`high - low`: the scale that maps the variable onto [0, 1]."""
        return self.high - self.low


@dataclass(frozen=True)
class Action:
    """One discrete action and the push it applies to each spatial dimension."""

    name: str
    push: tuple[float, ...]


@dataclass(frozen=True)
class TaskSpec:
    """Everything a learner, a dataset or a mapping needs to know about a task."""

    id: str
    """Short task id, e.g. `mc2d-standard`."""
    gym_id: str
    """The Gymnasium id it is registered under."""
    variables: tuple[Variable, ...]
    """State variables in observation order."""
    actions: tuple[Action, ...]
    """Discrete actions in index order."""
    force: float
    """Acceleration of one push (velocity change per step)."""
    goal: tuple[tuple[str, float], ...] | None
    """Episode terminates when every named variable is >= its threshold; None: no goal."""
    max_episode_steps: int = 500
    """Step limit (truncation), applied by the Gymnasium registration."""
    gravity: float = 0.0025
    """Gravity coefficient g in `v += -g cos(3p)` (the paper's 0.025 is an erratum)."""
    start: tuple[float, ...] = ()
    """Unperturbed start state, in observation order."""
    start_noise: float = 0.005
    """Half-width of the uniform perturbation of every position at task initialization."""
    walls: str = "left"
    """Which walls stop a dimension's velocity: `left` (2D) or `both` (3D)."""
    reward: float = -1.0
    """Reward of every step."""
    description: str = field(default="", compare=False)
    """One line for tables."""

    # --- derived views -----------------------------------------------------
    @property
    def variable_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.variables)

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actions)

    @property
    def n_dims(self) -> int:
        """Number of state variables."""
        return len(self.variables)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def low(self) -> np.ndarray:
        return np.array([v.low for v in self.variables], dtype=np.float64)

    @property
    def high(self) -> np.ndarray:
        return np.array([v.high for v in self.variables], dtype=np.float64)

    def index(self, name: str) -> int:
        """Position of the variable `name` in the state vector."""
        try:
            return self.variable_names.index(name)
        except ValueError:
            raise KeyError(
                f"task {self.id!r} has no state variable {name!r}; it has {', '.join(self.variable_names)}"
            ) from None

    def action_index(self, name: str) -> int:
        """Index of the action `name`."""
        try:
            return self.action_names.index(name)
        except ValueError:
            raise KeyError(
                f"task {self.id!r} has no action {name!r}; it has {', '.join(self.action_names)}"
            ) from None

    def at_goal(self, states: np.ndarray) -> np.ndarray:
        """Whether each raw state (..., d) meets the goal (all False for a task without one)."""
        states = np.asarray(states, dtype=np.float64)
        at = np.full(states.shape[:-1], self.goal is not None)
        for name, threshold in self.goal or ():
            at &= states[..., self.index(name)] >= threshold
        return at

    def scale(self, states: np.ndarray) -> np.ndarray:
        """Map raw states onto the unit hypercube (by each variable's range)."""
        return (np.asarray(states, dtype=np.float64) - self.low) / (self.high - self.low)

    def unscale(self, scaled: np.ndarray) -> np.ndarray:
        """Inverse of `scale`."""
        return np.asarray(scaled, dtype=np.float64) * (self.high - self.low) + self.low

    # --- JSON --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TaskSpec:
        try:
            return cls(
                id=data["id"],
                gym_id=data["gym_id"],
                variables=tuple(Variable(**v) for v in data["variables"]),
                actions=tuple(Action(name=a["name"], push=tuple(a["push"])) for a in data["actions"]),
                force=float(data["force"]),
                goal=None if data["goal"] is None else tuple((str(n), float(t)) for n, t in data["goal"]),
                max_episode_steps=int(data["max_episode_steps"]),
                gravity=float(data["gravity"]),
                start=tuple(float(x) for x in data["start"]),
                start_noise=float(data["start_noise"]),
                walls=str(data["walls"]),
                reward=float(data["reward"]),
                description=str(data.get("description", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a valid TaskSpec: {exc!r}") from None

    @classmethod
    def from_json(cls, text: str) -> TaskSpec:
        return cls.from_dict(json.loads(text))
