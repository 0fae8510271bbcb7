"""Reading JSON that a user or another tool may have edited: exact types, sane values, facts that agree.

Python's `bool` is an `int` and `int("3")` is 3, so a loose reader takes
`"schema_version": true` for version 1 and `"episodes": 2.5` for 2. These readers
check the exact JSON type first and say which field holds what; every failure is
a `DatasetError` naming the file and the field.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from pipeline import tasks
from pipeline.store.schema import DatasetError
from pipeline.tasks.spec import TaskSpec, check_spec

T = TypeVar("T")

JSON_TYPES = {bool: "true/false", int: "a whole number", float: "a number", str: "a string"}


def json_type(value: object) -> str:
    """How a message names the JSON type of `value`: 'a string', 'true/false', 'a list', ..."""
    if value is None:
        return "null"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return JSON_TYPES.get(type(value), type(value).__name__)


class Fields:
    """The fields of one JSON object of a file, read with exact types; errors name `where` and the field."""

    def __init__(self, data: object, where: str, name: str = "") -> None:
        self.where, self.name = where, name
        if not isinstance(data, dict):
            self.fail(f"is {json_type(data)}, not an object")
        self.data: dict[str, Any] = data  # type: ignore[assignment]

    def fail(self, problem: str, key: str | None = None) -> None:
        field = ".".join(part for part in (self.name, key) if part)
        raise DatasetError(f"{self.where}: {field or 'the file'} {problem}; re-record the dataset")

    def get(self, key: str, kind: type[T], default: T | None = None) -> T:
        """The value of `key`, which must be exactly of `kind` (an int for a float is fine)."""
        if key not in self.data:
            if default is not None:
                return default
            self.fail("is missing", key)
        value = self.data[key]
        if kind is float and type(value) is int:
            value = float(value)
        if type(value) is not kind:
            self.fail(f"is {json_type(value)} ({value!r:.40}), not {json_type(kind())}", key)
        return value

    def whole(self, key: str, minimum: int = 0) -> int:
        value = self.get(key, int)
        if value < minimum:
            self.fail(f"is {value}, below {minimum}", key)
        return value

    def items(
        self, key: str, read: Callable[[Any, str], T], default: list[Any] | None = None
    ) -> tuple[T, ...]:
        """Every element of the list `key`, each read by `read(element, its name)`."""
        values = self.get(key, list, default)
        return tuple(read(v, f"{key}[{i}]") for i, v in enumerate(values))

    def number(self, value: object, name: str) -> float:
        """`value` as a float if it is a JSON number (not true/false)."""
        return self.element(float(value) if type(value) is int else value, name, float)

    def element(self, value: object, name: str, kind: type[T]) -> T:
        if type(value) is not kind:
            self.fail(f"is {json_type(value)} ({value!r:.40}), not {json_type(kind())}", name)
        return value  # type: ignore[return-value]


def task_problem(spec: TaskSpec) -> str:
    """What makes a task read from a file unusable or self-contradictory ('' if nothing).

    A built-in id (or Gymnasium id) with other variables or another Gymnasium id (or id) contradicts
    itself: the checks would hold its tuples to one task while the id names another.
    """
    return check_spec(spec) or _builtin_contradiction(spec)


def _builtin_contradiction(spec: TaskSpec) -> str:
    by_gym_id = {s.gym_id: s for s in tasks.SPECS.values()}
    for known, how in ((tasks.SPECS.get(spec.id), "id"), (by_gym_id.get(spec.gym_id), "Gymnasium id")):
        if known is None:
            continue
        if known.id != spec.id or known.gym_id != spec.gym_id or known.variable_names != spec.variable_names:
            return (
                f"the task contradicts itself: its {how} names built-in task {known.id} ({known.gym_id}, "
                f"variables {', '.join(known.variable_names)}), but it says id {spec.id}, Gymnasium id "
                f"{spec.gym_id}, variables {', '.join(spec.variable_names)}"
            )
    return ""


def read_task(data: object, where: str) -> TaskSpec:
    """A `TaskSpec` from JSON (today's form, or schema 1's), with exact types and `task_problem` refused."""
    f = Fields(data, where, "task")
    for key, kind in (("id", str), ("gym_id", str), ("variables", list), ("actions", list)):
        f.get(key, kind)
    f.whole("max_episode_steps", 1)
    for i, v in enumerate(f.data["variables"]):
        var = Fields(v, where, f"task.variables[{i}]")
        var.get("name", str), var.get("low", float), var.get("high", float), var.get("unit", str, "")
        if var.data.get("period") is not None:
            var.get("period", float)
    for i, a in enumerate(f.data["actions"]):
        Fields(a, where, f"task.actions[{i}]").get("name", str)
    if "force" in f.data:  # schema 1: a Mountain Car task with its physics
        for key in ("force", "gravity", "reward", "start_noise"):
            f.get(key, float)
    else:
        pair = f.get("reward_range", list)
        if len(pair) != 2:
            f.fail(f"is {pair!r:.40}, not a [low, high] pair", "reward_range")
        for i, x in enumerate(pair):
            f.number(x, f"reward_range[{i}]")
        f.get("discount", float, 1.0), f.get("success", str, "terminated"), f.get("family", str, "")
        f.get("make_kwargs", dict, {}), f.get("attributes", dict, {})
    if f.data.get("goal") is not None:
        for i, pair in enumerate(f.get("goal", list)):
            if not (isinstance(pair, list) and len(pair) == 2 and type(pair[0]) is str):
                f.fail(f"is {pair!r:.40}, not a [variable, threshold] pair", f"goal[{i}]")
            f.number(pair[1], f"goal[{i}][1]")
    try:
        spec = TaskSpec.from_dict(f.data)
    except ValueError as exc:
        raise DatasetError(f"{where}: task is {exc}; re-record the dataset") from None
    problem = task_problem(spec)
    if problem:
        raise DatasetError(f"{where}: {problem}; re-record the dataset")
    return spec
