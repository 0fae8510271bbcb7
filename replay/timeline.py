"""What every view of a recording shares: episodes as arrays, their time columns, per-episode plots.

Per-step entities get one row per transition, on the timelines `step`
(global, across the run) and `episode`; per-episode entities one row per
episode, at its first step (trajectories) or its last (steps, return,
success, statistics). Every `log_*` function sends a whole batch of finished
episodes (`Episodes`) with one `send_columns` call per entity.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import rerun as rr

from pipeline.tasks.spec import TaskSpec


@dataclass(frozen=True)
class EpisodeLog:
    """One episode's transitions as arrays: what the logger buffers and what a dataset holds."""

    episode: int
    """Episode index."""
    first_step: int
    """Global step index (timeline `step`) of the episode's first transition."""
    states: np.ndarray
    """(n, d) float64: the state of every transition."""
    actions: np.ndarray
    """(n,) int64: the action taken at each state."""
    rewards: np.ndarray
    """(n,) float64."""
    final_state: np.ndarray
    """(d,) the state after the last transition."""
    success: bool
    """The episode succeeded by its task's rule (`TaskSpec.succeeded`)."""
    stats: Mapping[str, float] = field(default_factory=dict)
    """Per-episode statistics the agent reported."""

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def ret(self) -> float:
        return float(self.rewards.sum())

    @property
    def trajectory(self) -> np.ndarray:
        """(n + 1, d) every state visited, the final one included."""
        return np.vstack([self.states, self.final_state[None, :]])

    @property
    def last_step(self) -> int:
        return self.first_step + max(self.steps - 1, 0)


class Episodes:
    """A batch of finished episodes, concatenated once for every entity to send."""

    def __init__(self, episodes: Sequence[EpisodeLog]) -> None:
        self.logs = tuple(e for e in episodes if e.steps)

    def __len__(self) -> int:
        return len(self.logs)

    @cached_property
    def states(self) -> np.ndarray:
        """(total steps, d) every transition's state."""
        return np.vstack([e.states for e in self.logs])

    @cached_property
    def actions(self) -> np.ndarray:
        return np.concatenate([e.actions for e in self.logs])

    @cached_property
    def trajectories(self) -> np.ndarray:
        """(total steps + episodes, d) every episode's `trajectory`, one after the other."""
        return np.vstack([e.trajectory for e in self.logs])

    def per_step(self) -> list[rr.TimeColumn]:
        """Time columns of the per-step rows (made once a batch: every per-step entity sends them)."""
        return self._per_step

    @cached_property
    def _per_step(self) -> list[rr.TimeColumn]:
        return [
            rr.TimeColumn(
                "step", sequence=np.concatenate([np.arange(e.first_step, e.last_step + 1) for e in self.logs])
            ),
            rr.TimeColumn(
                "episode", sequence=np.concatenate([np.full(e.steps, e.episode) for e in self.logs])
            ),
        ]

    def per_episode(self, at_end: bool, logs: Sequence[EpisodeLog] | None = None) -> list[rr.TimeColumn]:
        """Time columns of one row per episode, at its first step or (`at_end`) its last."""
        logs = self.logs if logs is None else logs
        return [
            rr.TimeColumn("episode", sequence=[e.episode for e in logs]),
            rr.TimeColumn("step", sequence=[e.last_step if at_end else e.first_step for e in logs]),
        ]


def set_time(rec: rr.RecordingStream, episode: int, step: int) -> None:
    """Point the stateful clock (used by `rec.log`) at one episode and global step."""
    rec.set_time("episode", sequence=episode)
    rec.set_time("step", sequence=step)


def log_episode_steps(rec: rr.RecordingStream, eps: Episodes) -> None:
    """`episode/steps`: each episode's length, a time series over episodes."""
    columns = rr.Scalars.columns(scalars=[float(e.steps) for e in eps.logs])
    rec.send_columns("episode/steps", indexes=eps.per_episode(at_end=True), columns=columns)


def log_episode_return(rec: rr.RecordingStream, eps: Episodes) -> None:
    """`episode/return`: the sum of each episode's rewards."""
    columns = rr.Scalars.columns(scalars=[e.ret for e in eps.logs])
    rec.send_columns("episode/return", indexes=eps.per_episode(at_end=True), columns=columns)


GUARD_PREFIX = "guard_"
"""Statistics of the negative-transfer guard (`pipeline.agents.fitted_rmax.guard`): logged under `guard/`."""


def stat_entity(name: str) -> str:
    """Where a statistic goes: `guard/<rest>` for the transfer guard's, else `agent/<name>`."""
    if name.startswith(GUARD_PREFIX):
        return f"guard/{rr.escape_entity_path_part(name.removeprefix(GUARD_PREFIX))}"
    return f"agent/{rr.escape_entity_path_part(name)}"


def log_agent_stats(rec: rr.RecordingStream, eps: Episodes) -> None:
    """`agent/<name>` (and `guard/<name>`): each statistic the agent reported at the episodes' ends."""
    names = sorted({name for e in eps.logs for name in e.stats})
    for name in names:
        logs = [e for e in eps.logs if name in e.stats]
        columns = rr.Scalars.columns(scalars=[float(e.stats[name]) for e in logs])
        path = stat_entity(name)
        rec.send_columns(path, indexes=eps.per_episode(at_end=True, logs=logs), columns=columns)


def log_episode_success(rec: rr.RecordingStream, eps: Episodes) -> None:
    """`episode/success`: 1 where the episode succeeded by its task's rule, else 0."""
    columns = rr.Scalars.columns(scalars=[float(e.success) for e in eps.logs])
    rec.send_columns("episode/success", indexes=eps.per_episode(at_end=True), columns=columns)


def log_per_episode(rec: rr.RecordingStream, eps: Episodes) -> None:
    """The per-episode plots every view has: steps, return, success and the agent's statistics."""
    log_episode_steps(rec, eps)
    log_episode_return(rec, eps)
    log_episode_success(rec, eps)
    log_agent_stats(rec, eps)


def log_run_info(rec: rr.RecordingStream, task: TaskSpec, text: str) -> None:
    """`run/info`: what was run, as markdown, static."""
    variables = ", ".join(f"`{v.name}` in [{v.low:g}, {v.high:g}]" for v in task.variables)
    low, high = task.reward_range
    body = (
        f"# {task.id}\n\n{task.description}\n\n- variables: {variables}\n"
        f"- actions: {', '.join(task.action_names)}\n"
        f"- reward per step in [{low:g}, {high:g}], discount {task.discount:g}; "
        f"an episode succeeds when it is {task.success}\n\n{text}"
    )
    rec.log("run/info", rr.TextDocument(body, media_type=rr.MediaType.MARKDOWN), static=True)
