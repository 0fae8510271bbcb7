"""The negative-transfer guard of Fitted R-MAX with a source (`FittedRMaxConfig.transfer_guard`).

Plain TIMBREL trusts every translated instance. A source that cannot say
where the target's episodes end (say, one recorded in a task with no goal)
then fills every (x, a) at once with transitions that never terminate: no
optimism is left, undiscounted values sink to the value floor everywhere,
the greedy actions tie and the learner repeats one action forever. The
guard works from what the learner is given, the target `TaskSpec` and the
translated instances, and from its own values; nothing in it knows a task:

- `goal`: a translated instance that predicts, at the (x, a) it would fill,
  a successor (the relative effect `x + s'_i - s_i`) that meets the target's
  goal (`TaskSpec.at_goal`), but did not end its episode, contradicts the
  target task, whose episodes end there. It is dropped, so that (x, a)
  stays optimistic unless other instances fill it.
- `floor`: when the best value at the state the agent acts in is at the
  value floor (the model, source included, says there is no way out) while
  rows still use source instances, the source is switched off for the rest
  of the trial: those rows fall back on own data alone (unknown, hence
  optimistic, where that is short), and the values are re-planned from V_max.
- `tie`: at the value floor, exact ties of the greedy action are broken with
  the agent's seeded generator instead of going to the lowest index (the
  paper's footnote 2); elsewhere ties still go to the lowest index.

`on` (the default) is `floor` alone; `none` is the paper's TIMBREL; `goal`,
`tie` and `all` (the three) are there for comparisons. Why `floor`, with the
measurements: docs/guard.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.core.instances import Neighbours
from pipeline.tasks.spec import TaskSpec


@dataclass(frozen=True)
class Guard:
    """Which parts of the guard are on."""

    goal: bool = False
    """Drop translated instances that reach the target's goal without ending their episode."""
    floor: bool = False
    """Switch the source off once the value where the agent acts is at the value floor."""
    tie: bool = False
    """Break exact ties at the value floor with the agent's seeded generator."""

    @property
    def active(self) -> bool:
        return self.goal or self.floor or self.tie


GUARDS: dict[str, Guard] = {
    "on": Guard(floor=True),
    "none": Guard(),
    "goal": Guard(goal=True),
    "floor": Guard(floor=True),
    "tie": Guard(tie=True),
    "all": Guard(goal=True, floor=True, tie=True),
}
"""Guards by name: `on` is the default, `none` the paper's TIMBREL, the rest parts and mixes (comparisons)."""

FLOOR_BAND = 0.01
"""A value counts as at the floor within this fraction of (V_max - floor) above it."""


def guard_of(name: str) -> Guard:
    """The guard called `name`, or a ValueError listing the names."""
    try:
        return GUARDS[name]
    except KeyError:
        raise ValueError(f"unknown transfer_guard {name!r}; choose one of {', '.join(GUARDS)}") from None


def at_floor(value: float, v_max: float, floor: float) -> bool:
    """Whether `value` is at the value floor (within `FLOOR_BAND` of the range above it)."""
    return bool(value <= floor + FLOOR_BAND * (v_max - floor))


def drop_goal_contradictions(task: TaskSpec, xs: np.ndarray, nb: Neighbours) -> tuple[Neighbours, np.ndarray]:
    """`nb` without the instances that, at the query states `xs` (m, d, raw), predict a successor at
    `task`'s goal without ending the episode; and how many each row lost.

    The prediction is the model's: the relative effect `x + (s'_i - s_i)`. Kept instances stay in
    their order and come first (the padded layout `Neighbours` promises).
    """
    predicted = np.asarray(xs, dtype=np.float64)[:, None, :] + (nb.next_states - nb.states)
    wrong = nb.valid & ~nb.terminated & task.at_goal(predicted)
    dropped = wrong.sum(axis=1)
    if not dropped.any():
        return nb, dropped
    keep = nb.valid & ~wrong
    order = np.argsort(~keep, axis=1, kind="stable")

    def take(a: np.ndarray) -> np.ndarray:
        idx = order if a.ndim == 2 else order[:, :, None]
        return np.take_along_axis(a, idx, axis=1)

    valid = np.take_along_axis(keep, order, axis=1)
    kept = Neighbours(
        take(nb.states), take(nb.next_states), take(nb.rewards), take(nb.terminated), valid, nb.round_size
    )
    return kept, dropped


class Moment(NamedTuple):
    """Where in a trial something happened."""

    episode: int
    """The episode, from 0."""
    step: int
    """The step within it."""


@dataclass
class GuardLog:
    """What the guard did, for the per-episode table and the one-line note of `timbrel learn`."""

    fetched: int = 0
    """Translated instances the grid's rows were offered (own weight short of the threshold)."""
    dropped: int = 0
    """Of those, dropped for reaching the target's goal without ending their episode."""
    off_at: Moment | None = None
    """Where `floor` switched the source off; None: it did not."""
    ties: int = 0
    """Greedy ties broken at random at the value floor, this episode."""

    def stats(self) -> dict[str, float]:
        """The per-episode columns (`guard_*`); `ties` restarts at every episode."""
        out = {
            "guard_dropped": float(self.dropped),
            "guard_dropped_share": self.dropped / self.fetched if self.fetched else 0.0,
            "guard_source_off": float(self.off_at is not None),
            "guard_ties": float(self.ties),
        }
        self.ties = 0
        return out

    def note(self, target: TaskSpec) -> str | None:
        """One line saying what the guard did to transfer, and why; None if it did nothing to it."""
        parts = []
        if self.dropped:
            parts.append(
                f"dropped {self.dropped} of {self.fetched} translated source instances "
                f"({100 * self.dropped / self.fetched:.1f}%): they reach {target.id}'s goal but did not "
                "end their episode in the source"
            )
        if self.off_at is not None:
            off = self.off_at
            parts.append(
                f"switched the source off in episode {off.episode + 1}, step {off.step}: with it the model "
                "left no way out of the value floor"
            )
        if not parts:
            return None
        return f"transfer guard {'; '.join(parts)} (--set transfer_guard=none: the paper's TIMBREL)"
