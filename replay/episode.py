"""Episodes of car motion, sent to rerun in bulk: one `log_*` function per entity path.

Every function sends a whole batch of finished episodes (`Episodes`) with one
`send_columns` call. Per-step entities (`mountain/car`, `mountain/action`,
`plane/car`) get one row per transition, on the timelines `step` (global,
across the run) and `episode`. Per-episode entities get one row per episode, at
its first step (trajectories) or its last step (steps, return, statistics).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import rerun as rr

from pipeline.tasks.mountain_car import PHYSICS
from pipeline.tasks.spec import TaskSpec
from replay.scene import ARROW_LENGTH, CAR_LIFT, Plane, is_3d, on_mountain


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
    goal: bool
    """The episode ended at the goal (terminated)."""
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

    def per_step(self) -> list[rr.TimeColumn]:
        """Time columns of the per-step rows."""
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


def log_car(rec: rr.RecordingStream, task: TaskSpec, eps: Episodes) -> None:
    """`mountain/car`: the car on the mountain at every step."""
    if is_3d(task):
        columns = rr.Points3D.columns(positions=on_mountain(task, eps.states, lift=CAR_LIFT))
    else:
        columns = rr.Points2D.columns(positions=on_mountain(task, eps.states))
    rec.send_columns("mountain/car", indexes=eps.per_step(), columns=columns)


def log_action(rec: rr.RecordingStream, task: TaskSpec, eps: Episodes) -> None:
    """`mountain/action`: an arrow from the car in the direction of the action's push.

    The action index is its class id: name and colour come from the entity's
    annotation context (`scene.log_styles`), so no strings are sent per step.
    """
    pushes = np.array(PHYSICS[task.id].pushes, dtype=np.float64)[eps.actions] * ARROW_LENGTH
    zeros = np.zeros(len(eps.actions))
    if is_3d(task):
        origins = on_mountain(task, eps.states, lift=CAR_LIFT)
        vectors = np.column_stack([pushes[:, :2], zeros])
        columns = rr.Arrows3D.columns(origins=origins, vectors=vectors, class_ids=eps.actions)
    else:
        vectors = np.column_stack([pushes[:, 0], zeros])
        columns = rr.Arrows2D.columns(
            origins=on_mountain(task, eps.states), vectors=vectors, class_ids=eps.actions
        )
    rec.send_columns("mountain/action", indexes=eps.per_step(), columns=columns)


def log_trajectory(rec: rr.RecordingStream, task: TaskSpec, eps: Episodes) -> None:
    """`mountain/trajectory`: each episode's whole path, shown from the episode's first step."""
    strips = [on_mountain(task, e.trajectory, lift=0.01) for e in eps.logs]
    strip_type = rr.LineStrips3D if is_3d(task) else rr.LineStrips2D
    columns = strip_type.columns(strips=strips, radii=np.full(len(strips), 0.008))
    rec.send_columns("mountain/trajectory", indexes=eps.per_episode(at_end=False), columns=columns)


def log_plane_car(rec: rr.RecordingStream, plane: Plane, eps: Episodes) -> None:
    """`plane/car`: the car's state in the state plane at every step."""
    columns = rr.Points2D.columns(positions=plane.pixels(eps.states))
    rec.send_columns("plane/car", indexes=eps.per_step(), columns=columns)


def log_plane_trajectory(rec: rr.RecordingStream, plane: Plane, eps: Episodes) -> None:
    """`plane/trajectory`: each episode's path through the state plane."""
    strips = [plane.pixels(e.trajectory) for e in eps.logs]
    columns = rr.LineStrips2D.columns(strips=strips, radii=np.full(len(strips), 0.4))
    rec.send_columns("plane/trajectory", indexes=eps.per_episode(at_end=False), columns=columns)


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


def log_episodes(rec: rr.RecordingStream, task: TaskSpec, plane: Plane, eps: Episodes) -> None:
    """Everything a batch of episodes shows: one bulk call per entity."""
    if not len(eps):
        return
    log_car(rec, task, eps)
    log_action(rec, task, eps)
    log_trajectory(rec, task, eps)
    log_plane_car(rec, plane, eps)
    log_plane_trajectory(rec, plane, eps)
    log_episode_steps(rec, eps)
    log_episode_return(rec, eps)
    log_agent_stats(rec, eps)
