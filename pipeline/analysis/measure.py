"""What the reports measure per episode, and in which words: a task's own notion of better and of success.

A task whose every step's reward is -1 (`TaskSpec.constant_reward == -1`, the paper's Mountain Car
tasks) has return = -steps: its reports speak of steps per episode, fewer being better, and, where an
episode succeeds by terminating, of reaching the goal, as the paper does. Any other task is judged by
its return per episode, higher being better, and its success by the task's rule
(`TaskSpec.success`), in words that say neither "steps" nor "goal".

>>> from pipeline.tasks.spec import Action, Variable
>>> STEPS.per_episode, STEPS.better_than(400.0, 500.0)
('steps per episode', True)
>>> r = measure_for(TaskSpec("t", "T-v0", (Variable("x", 0, 1),), (Action("a"),), 10, (1.0, 1.0),
...                          success="truncated"))
>>> r.per_episode, r.better_than(400.0, 500.0), r.rule
('return per episode', False, 'it lasts to its step limit without terminating')
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline import tasks
from pipeline.tasks.spec import TaskSpec

RULES = {
    "terminated": "it terminates (ends before its step limit)",
    "truncated": "it lasts to its step limit without terminating",
}
"""Each success rule (`pipeline.tasks.spec.SUCCESS_RULES`), to end "an episode succeeds when"."""


@dataclass(frozen=True)
class Measure:
    """How a report reads and words one task's episodes."""

    column: str
    """The episode table's column it compares (`steps` or `return`)."""
    lower_is_better: bool
    """Fewer is better (steps), or more (return)."""
    name: str
    """The quantity in a table header: "steps", "return"."""
    better: str
    """A condition's advantage, as in "takes significantly fewer steps"."""
    worse: str
    """The other way: "more steps", "a lower return"."""
    succeeds: str
    """An episode's success, present tense: "reaches the goal", "succeeds"."""
    succeeded: str
    """Past tense: "reached the goal", "succeeded"."""
    first: str
    """The first successful episode: "first goal", "first success"."""
    rule: str = ""
    """When an episode succeeds, "" where `succeeds` says it (the goal)."""

    @property
    def per_episode(self) -> str:
        return f"{self.name} per episode"

    @property
    def goal(self) -> bool:
        """Success is reaching the goal (the paper's words), not the task's rule spelled out."""
        return self.succeeds == "reaches the goal"

    def better_than(self, a: float, b: float) -> bool:
        """Whether `a` is better than `b` (lower steps, higher return)."""
        return bool(a < b) if self.lower_is_better else bool(a > b)

    @property
    def sign(self) -> float:
        """+1 where lower is better, -1 where higher is: `sign * (a - b) < 0` means a is better."""
        return 1.0 if self.lower_is_better else -1.0

    @property
    def worse_alternative(self) -> str:
        """scipy's `alternative` of the one-sided test "the first sample is worse"."""
        return "greater" if self.lower_is_better else "less"


STEPS = Measure("steps", True, "steps", "takes significantly fewer steps", "more steps", "reaches the goal",
                "reached the goal", "first goal")  # fmt: skip
"""The paper's measure: steps per episode to the goal (Mountain Car: every step costs -1)."""

RETURN = Measure("return", False, "return", "has a significantly higher return", "a lower return", "succeeds",
                 "succeeded", "first success", RULES["terminated"])  # fmt: skip
"""Any other task's: the return per episode, higher is better, success by the task's rule."""


def measure_for(spec: TaskSpec) -> Measure:
    """The measure of a task: steps where every reward is -1, else its return; success by its rule."""
    rule = RULES.get(spec.success, f"it succeeds by the rule {spec.success!r}")
    if spec.constant_reward == -1:
        return STEPS if spec.success == "terminated" else _steps_by(rule)
    return Measure(**{**RETURN.__dict__, "rule": rule})


def _steps_by(rule: str) -> Measure:
    words = ("succeeds", "succeeded", "first success", rule)
    return Measure("steps", True, "steps", STEPS.better, STEPS.worse, *words)


def measure_of(task: str, steps: Sequence[np.ndarray] = (), returns: Sequence[np.ndarray] = ()) -> Measure:
    """The measure of the task a condition names (its id or task file, `tasks.resolve`).

    A task timbrel cannot resolve (a task file no longer where it was) is judged from its tables: steps
    where every episode's return is minus its steps (every reward -1), else return; success as the
    tables record it.
    """
    try:
        return measure_for(tasks.resolve(task))
    except (ValueError, OSError):
        pass
    every = list(zip(steps, returns, strict=True))
    if every and all(np.array_equal(np.asarray(r), -np.asarray(s)) for s, r in every):
        return _steps_by("its table says it did")
    return Measure(**{**RETURN.__dict__, "rule": "its table says it did (by the task's rule)"})


def read_values(task: str, tables: Sequence[Path]) -> tuple[Measure, np.ndarray]:
    """The measure of `task` and its (trials, episodes) values from trial tables (NaN-padded)."""
    import pyarrow.parquet as pq

    from pipeline.analysis import stats

    read = [pq.read_table(path, columns=["steps", "return"]) for path in tables]
    steps = [t.column("steps").to_numpy().astype(float) for t in read]
    returns = [t.column("return").to_numpy().astype(float) for t in read]
    measure = measure_of(task, steps, returns)
    return measure, stats.stack(steps if measure.column == "steps" else returns)


def common(measures: Sequence[Measure], what: str) -> Measure:
    """The one measure of several conditions compared together, or a `ValueError` naming `what`."""
    found = list(dict.fromkeys(measures))
    if len(found) > 1:
        names = " and ".join(m.per_episode for m in found)
        raise ValueError(f"{what}: its conditions measure {names}; compare conditions of like tasks only")
    return found[0] if found else STEPS
