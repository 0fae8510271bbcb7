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
    relevance: bool = False
    """Leave out, per region and action, sources whose translated instances the target's own contradict
    (`relevance.py`); several sources are ranked by it."""
    explore: bool = False
    """With `relevance`: hold a source whose data hold no episode's end back from a region until the
    target's own data there confirm it (R-MAX's optimism stays where the target has not been)."""

    @property
    def active(self) -> bool:
        return self.goal or self.floor or self.tie or self.relevance


GUARDS: dict[str, Guard] = {
    "on": Guard(floor=True),
    "none": Guard(),
    "goal": Guard(goal=True),
    "floor": Guard(floor=True),
    "tie": Guard(tie=True),
    "all": Guard(goal=True, floor=True, tie=True),
    "relevance": Guard(floor=True, relevance=True, explore=True),
    "agree": Guard(relevance=True),
}
"""Guards by name: `on` is the default, `none` the paper's TIMBREL, `relevance` the floor rule with
relevance and the drive-to-explore rule (docs/guard.md), the rest parts and mixes (comparisons; `agree`:
relevance alone)."""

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


@dataclass
class RelevanceNote:
    """The `relevance` part's decisions per source, as of the last episode's end."""

    names: list[str]
    """The sources, in the order given."""
    regions: int
    """(action, region) pairs it decides on, per source."""
    dropped: list[int]
    """Per source: pairs where the target's own data contradict it (left out)."""
    held: list[int]
    """Per source: (x, a) it may not fill until the target tries them (`explore`)."""
    explained: list[float]
    """Per source: share of the null error its predictions explain, over all own instances (NaN: none)."""
    ends: list[bool]
    """Per source: its data hold an episode's end."""

    def lines(self) -> list[str]:
        out = []
        for j, name in enumerate(self.names):
            said = []
            if self.dropped[j]:
                said.append(
                    f"left out of {self.dropped[j]} of {self.regions} (action, region) pairs, where the "
                    "target's own instances contradict it"
                )
            if self.held[j]:
                said.append(
                    f"held back from the {self.held[j]} (x, a) the target has not tried yet (its data hold "
                    "no episode's end: there it could only take the drive to explore away)"
                )
            if said:
                ex = self.explained[j]
                score = "" if ex != ex else f", explaining {100 * ex:.0f}% of the target's own changes"
                parts = "; ".join(said)
                out.append(f"{name} {parts}{score}")
        return out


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
    relevance: RelevanceNote | None = None
    """With the `relevance` part: what it decided, per source (refreshed by the model)."""
    rebuilt: int = 0
    """Rows rebuilt because relevance changed a region's sources, this episode."""

    def stats(self) -> dict[str, float]:
        """The per-episode columns (`guard_*`); `ties` and `rebuilt` restart at every episode."""
        out = {
            "guard_dropped": float(self.dropped),
            "guard_dropped_share": self.dropped / self.fetched if self.fetched else 0.0,
            "guard_source_off": float(self.off_at is not None),
            "guard_ties": float(self.ties),
        }
        if self.relevance is not None:
            out["guard_rebuilt_rows"] = float(self.rebuilt)
            for j in range(len(self.relevance.names)):
                tag = "" if len(self.relevance.names) == 1 else f"_{j + 1}"
                out[f"guard_relevance{tag}"] = float(self.relevance.explained[j])
                out[f"guard_regions_dropped{tag}"] = float(self.relevance.dropped[j])
                out[f"guard_held{tag}"] = float(self.relevance.held[j])
        self.ties = self.rebuilt = 0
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
        if self.relevance is not None:
            parts.extend(self.relevance.lines())
        if not parts:
            return None
        return f"transfer guard {'; '.join(parts)} (--set transfer_guard=none: the paper's TIMBREL)"
