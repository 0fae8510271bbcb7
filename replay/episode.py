"""Mountain Car's episodes of car motion, sent to rerun in bulk: one `log_*` function per entity path.

The Mountain Car family's view (`replay.views.MountainCarView`). Every function
sends a whole batch of finished episodes (`replay.timeline.Episodes`) with one
`send_columns` call. Per-step entities (`mountain/car`, `mountain/action`,
`plane/car`) get one row per transition; the trajectories one row per episode,
at its first step; the per-episode plots are `replay.timeline`'s.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from pipeline.tasks.mountain_car import PHYSICS
from pipeline.tasks.spec import TaskSpec
from replay.plane import ACTION_COLORS
from replay.scene import ARROW_LENGTH, CAR_LIFT, Plane, is_3d, on_mountain
from replay.snapshot import ValueSnapshot
from replay.timeline import EpisodeLog, Episodes, log_per_episode, set_time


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


def log_episodes(rec: rr.RecordingStream, task: TaskSpec, plane: Plane, eps: Episodes) -> None:
    """Everything a batch of episodes shows: one bulk call per entity."""
    if not len(eps):
        return
    log_car(rec, task, eps)
    log_action(rec, task, eps)
    log_trajectory(rec, task, eps)
    log_plane_car(rec, plane, eps)
    log_plane_trajectory(rec, plane, eps)
    log_per_episode(rec, eps)


def log_mountain_sources(
    rec: rr.RecordingStream, task: TaskSpec, snap: ValueSnapshot, ep: EpisodeLog
) -> None:
    """`mountain/sources`: the source instances used this episode, on the target's mountain."""
    set_time(rec, ep.episode, ep.first_step)
    actions = np.asarray(snap.source_actions, dtype=np.int64)
    colors = ACTION_COLORS[actions % len(ACTION_COLORS)]
    if is_3d(task):
        points = on_mountain(task, snap.source_states, lift=CAR_LIFT) if len(actions) else np.zeros((0, 3))
        rec.log("mountain/sources", rr.Points3D(points, colors=colors, radii=0.015))
    else:
        points = on_mountain(task, snap.source_states) if len(actions) else np.zeros((0, 2))
        rec.log("mountain/sources", rr.Points2D(points, colors=colors, radii=0.015))
