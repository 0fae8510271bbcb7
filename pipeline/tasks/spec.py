"""`TaskSpec`: the one place the facts of a task live, as data.

Datasets, mappings, agents, reports and replay all read a task's variables,
actions, step limit, reward range, discount and success rule from here, and
nothing else: how the task moves (its physics) belongs to its environment.
Nothing relies on a variable's position in the state vector except through
`TaskSpec.index`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SUCCESS_RULES = ("terminated", "truncated")
"""What counts as success: `terminated` (the episode ended by reaching a goal, as in Mountain Car and
Acrobot) or `truncated` (it lasted to the step limit without terminating, as in CartPole)."""


@dataclass(frozen=True)
class Variable:
    """One state variable: its name, its range, its unit and, for an angle, its period."""

    name: str
    low: float
    high: float
    unit: str = ""
    period: float | None = None
    """None: a line. Else the variable wraps: `v` and `v + period` are the same state."""

    @property
    def span(self) -> float:
        """`high - low`: the scale that maps the variable onto [0, 1]."""
        return self.high - self.low


@dataclass(frozen=True)
class Action:
    """One discrete action, by name."""

    name: str


@dataclass(frozen=True)
class TaskSpec:
    """Everything a learner, a dataset or a mapping needs to know about a task."""

    id: str
    """Short task id, e.g. `mc2d-standard`: letters, digits and '-'."""
    gym_id: str
    """What `gymnasium.make` takes to build it (a registered id, or `module:Id`)."""
    variables: tuple[Variable, ...]
    """State variables in observation order."""
    actions: tuple[Action, ...]
    """Discrete actions in index order."""
    max_episode_steps: int
    """Step limit (truncation)."""
    reward_range: tuple[float, float]
    """The lowest and the highest reward of one step."""
    discount: float = 1.0
    """The discount gamma of the return a learner maximizes (1: undiscounted, the paper's tasks)."""
    success: str = "terminated"
    """What counts as a successful episode (`SUCCESS_RULES`)."""
    goal: tuple[tuple[str, float], ...] | None = None
    """Where the task states it: an episode terminates exactly when every named variable is >= its
    threshold. None: the task states no such test (it may still terminate, by its own rule)."""
    make_kwargs: tuple[tuple[str, Any], ...] = ()
    """Keyword arguments of `gymnasium.make`."""
    attributes: tuple[tuple[str, Any], ...] = ()
    """Set on `env.unwrapped` after `make`, in order."""
    family: str = ""
    """The built-in family it belongs to (`tasks.FAMILIES`), '' for a task of the user's own."""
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

    @property
    def constant_reward(self) -> float | None:
        """The reward of every step where the task has only one (-1 for Mountain Car), else None."""
        low, high = self.reward_range
        return low if low == high else None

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
        """Whether each raw state (..., d) meets the stated goal (all False for a task without one)."""
        states = np.asarray(states, dtype=np.float64)
        at = np.full(states.shape[:-1], self.goal is not None)
        for name, threshold in self.goal or ():
            at &= states[..., self.index(name)] >= threshold
        return at

    def succeeded(self, terminated: bool, truncated: bool) -> bool:
        """Whether an episode that ended so was a success by the task's rule."""
        return bool(terminated) if self.success == "terminated" else bool(truncated and not terminated)

    def scale(self, states: np.ndarray) -> np.ndarray:
        """Map raw states onto the unit hypercube (by each variable's range)."""
        return (np.asarray(states, dtype=np.float64) - self.low) / (self.high - self.low)

    def unscale(self, scaled: np.ndarray) -> np.ndarray:
        """Inverse of `scale`."""
        return np.asarray(scaled, dtype=np.float64) * (self.high - self.low) + self.low

    # --- JSON --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "gym_id": self.gym_id,
            "variables": [
                {"name": v.name, "low": v.low, "high": v.high, "unit": v.unit, "period": v.period}
                for v in self.variables
            ],
            "actions": [{"name": a.name} for a in self.actions],
            "max_episode_steps": self.max_episode_steps,
            "reward_range": list(self.reward_range),
            "discount": self.discount,
            "success": self.success,
            "goal": None if self.goal is None else [list(g) for g in self.goal],
            "make_kwargs": {k: v for k, v in self.make_kwargs},
            "attributes": {k: v for k, v in self.attributes},
            "family": self.family,
            "description": self.description,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TaskSpec:
        """A spec from `to_dict`'s form, or from schema version 1's (Mountain Car only, with its physics)."""
        if "force" in data:
            return _from_version_1(data)
        try:
            return cls(
                id=str(data["id"]),
                gym_id=str(data["gym_id"]),
                variables=tuple(_variable(v) for v in data["variables"]),
                actions=tuple(Action(name=str(a["name"])) for a in data["actions"]),
                max_episode_steps=int(data["max_episode_steps"]),
                reward_range=(float(data["reward_range"][0]), float(data["reward_range"][1])),
                discount=float(data.get("discount", 1.0)),
                success=str(data.get("success", "terminated")),
                goal=None if data.get("goal") is None else tuple((str(n), float(t)) for n, t in data["goal"]),
                make_kwargs=tuple(sorted(dict(data.get("make_kwargs", {})).items())),
                attributes=tuple(dict(data.get("attributes", {})).items()),
                family=str(data.get("family", "")),
                description=str(data.get("description", "")),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"not a valid TaskSpec: {exc!r}") from None

    @classmethod
    def from_json(cls, text: str) -> TaskSpec:
        return cls.from_dict(json.loads(text))


def _variable(v: dict[str, Any]) -> Variable:
    """One variable of `to_dict`'s form."""
    period = v.get("period")
    return Variable(
        str(v["name"]), float(v["low"]), float(v["high"]), str(v.get("unit", "")),
        None if period is None else float(period),
    )  # fmt: skip


def _from_version_1(data: dict[str, Any]) -> TaskSpec:
    """A schema-1 task (a Mountain Car task with its physics inline) as the spec it is now.

    Version 1 carried the physics (force, gravity, walls, pushes, start); the spec keeps what a learner
    and a dataset need, and the Mountain Car family keeps the physics by task id.
    """
    try:
        reward = float(data["reward"])
        return TaskSpec(
            id=str(data["id"]),
            gym_id=str(data["gym_id"]),
            variables=tuple(
                Variable(str(v["name"]), float(v["low"]), float(v["high"]), str(v.get("unit", "")))
                for v in data["variables"]
            ),
            actions=tuple(Action(name=str(a["name"])) for a in data["actions"]),
            max_episode_steps=int(data["max_episode_steps"]),
            reward_range=(reward, reward),
            goal=None if data["goal"] is None else tuple((str(n), float(t)) for n, t in data["goal"]),
            family="mountain-car",
            description=str(data.get("description", "")),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not a valid TaskSpec (schema 1): {exc!r}") from None


def check_spec(spec: TaskSpec) -> str:
    """What makes a spec unusable ('' if nothing): the checks every task, built-in or a file's, passes."""
    names = spec.variable_names
    if not spec.variables or len(set(names)) != len(names):
        return f"task {spec.id} needs one or more variables with distinct names, it has {list(names)}"
    for v in spec.variables:
        if not (math.isfinite(v.low) and math.isfinite(v.high) and v.low < v.high):
            return f"variable {v.name} of task {spec.id} has range [{v.low}, {v.high}]"
        if v.period is not None and not (math.isfinite(v.period) and 0 < v.period <= v.span * (1 + 1e-9)):
            return f"variable {v.name} of task {spec.id} has period {v.period}, not in (0, its span {v.span}]"
    if not spec.actions or len(set(spec.action_names)) != spec.n_actions or spec.n_actions > 127:
        return f"task {spec.id} needs 1 to 127 actions with distinct names, it has {list(spec.action_names)}"
    low, high = spec.reward_range
    if not (math.isfinite(low) and math.isfinite(high) and low <= high):
        return f"task {spec.id} has reward range [{low}, {high}]"
    if not 0 < spec.discount <= 1:
        return f"task {spec.id} has discount {spec.discount}, not in (0, 1]"
    if spec.success not in SUCCESS_RULES:
        return f"task {spec.id} has success {spec.success!r}, not one of {', '.join(SUCCESS_RULES)}"
    if spec.max_episode_steps < 1:
        return f"task {spec.id} has step limit {spec.max_episode_steps}"
    unknown = [n for n, t in spec.goal or () if n not in names or not math.isfinite(t)]
    if unknown:
        return f"task {spec.id}'s goal names {unknown[0]}, which is no variable of it (or not finite)"
    return ""
