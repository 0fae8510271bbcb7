"""One episode of car motion, sent to rerun in bulk: one `log_*` function per entity path.

Per-step entities (`mountain/car`, `mountain/action`, `plane/car`) are sent as
columns with `send_columns`, one row per transition, on the timelines `step`
(global, across the run) and `episode`. Per-episode entities are one row at the
episode's first step (trajectories) or last step (steps, return, statistics).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from pipeline.tasks.spec import TaskSpec
from replay.scene import ACTION_COLORS, ARROW_LENGTH, CAR_LIFT, CAR_RADIUS, Plane, is_3d, on_mountain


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

    def step_indexes(self) -> list[rr.TimeColumn]:
        """The `step` and `episode` time columns of the per-step rows."""
        steps = np.arange(self.first_step, self.first_step + self.steps)
        return [
            rr.TimeColumn("step", sequence=steps),
            rr.TimeColumn("episode", sequence=np.full(self.steps, self.episode)),
        ]


def set_time(rec: rr.RecordingStream, episode: int, step: int) -> None:
    """Point the stateful clock (used by `rec.log`) at one episode and global step."""
    rec.set_time("episode", sequence=episode)
    rec.set_time("step", sequence=step)


def log_car(rec: rr.RecordingStream, task: TaskSpec, ep: EpisodeLog) -> None:
    """`mountain/car`: the car on the mountain at every step."""
    if is_3d(task):
        points = on_mountain(task, ep.states, lift=CAR_LIFT)
        columns = rr.Points3D.columns(positions=points, radii=np.full(ep.steps, CAR_RADIUS))
    else:
        columns = rr.Points2D.columns(
            positions=on_mountain(task, ep.states), radii=np.full(ep.steps, CAR_RADIUS)
        )
    rec.send_columns("mountain/car", indexes=ep.step_indexes(), columns=columns)


def log_action(rec: rr.RecordingStream, task: TaskSpec, ep: EpisodeLog) -> None:
    """`mountain/action`: an arrow from the car in the direction of the action's push, labelled."""
    pushes = np.array([a.push for a in task.actions], dtype=np.float64)[ep.actions] * ARROW_LENGTH
    names = np.array(task.action_names)[ep.actions].tolist()
    colors = ACTION_COLORS[ep.actions % len(ACTION_COLORS)]
    if is_3d(task):
        vectors = np.column_stack([pushes[:, :2], np.zeros(ep.steps)])
        columns = rr.Arrows3D.columns(
            origins=on_mountain(task, ep.states, lift=CAR_LIFT), vectors=vectors, labels=names, colors=colors
        )
    else:
        vectors = np.column_stack([pushes[:, 0], np.zeros(ep.steps)])
        columns = rr.Arrows2D.columns(
            origins=on_mountain(task, ep.states), vectors=vectors, labels=names, colors=colors
        )
    rec.send_columns("mountain/action", indexes=ep.step_indexes(), columns=columns)


def log_trajectory(rec: rr.RecordingStream, task: TaskSpec, ep: EpisodeLog) -> None:
    """`mountain/trajectory`: the whole path of the episode, shown from its first step."""
    set_time(rec, ep.episode, ep.first_step)
    strip = on_mountain(task, ep.trajectory, lift=0.01)
    archetype: rr.LineStrips2D | rr.LineStrips3D = (
        rr.LineStrips3D([strip], radii=0.008) if is_3d(task) else rr.LineStrips2D([strip], radii=0.008)
    )
    rec.log("mountain/trajectory", archetype)


def log_plane_car(rec: rr.RecordingStream, plane: Plane, ep: EpisodeLog) -> None:
    """`plane/car`: the car's state in the state plane at every step."""
    columns = rr.Points2D.columns(
        positions=plane.pixels(ep.states), radii=np.full(ep.steps, 1.5), draw_order=np.full(ep.steps, 50.0)
    )
    rec.send_columns("plane/car", indexes=ep.step_indexes(), columns=columns)


def log_plane_trajectory(rec: rr.RecordingStream, plane: Plane, ep: EpisodeLog) -> None:
    """`plane/trajectory`: the episode's path through the state plane."""
    set_time(rec, ep.episode, ep.first_step)
    rec.log("plane/trajectory", rr.LineStrips2D([plane.pixels(ep.trajectory)], radii=0.4, draw_order=45.0))


def _scalar(rec: rr.RecordingStream, path: str, ep: EpisodeLog, value: float) -> None:
    indexes = [
        rr.TimeColumn("episode", sequence=[ep.episode]),
        rr.TimeColumn("step", sequence=[ep.last_step]),
    ]
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=[value]))


def log_episode_steps(rec: rr.RecordingStream, ep: EpisodeLog) -> None:
    """`episode/steps`: the episode's length, a time series over episodes."""
    _scalar(rec, "episode/steps", ep, float(ep.steps))


def log_episode_return(rec: rr.RecordingStream, ep: EpisodeLog) -> None:
    """`episode/return`: the sum of the episode's rewards."""
    _scalar(rec, "episode/return", ep, ep.ret)


def log_agent_stats(rec: rr.RecordingStream, ep: EpisodeLog) -> None:
    """`agent/<name>`: each statistic the agent reported at the episode's end."""
    for name, value in ep.stats.items():
        _scalar(rec, f"agent/{rr.escape_entity_path_part(name)}", ep, float(value))


def log_episode(rec: rr.RecordingStream, task: TaskSpec, plane: Plane, ep: EpisodeLog) -> None:
    """Everything one episode shows, in a handful of bulk calls."""
    if ep.steps == 0:
        return
    log_car(rec, task, ep)
    log_action(rec, task, ep)
    log_trajectory(rec, task, ep)
    log_plane_car(rec, plane, ep)
    log_plane_trajectory(rec, plane, ep)
    log_episode_steps(rec, ep)
    log_episode_return(rec, ep)
    log_agent_stats(rec, ep)
