"""A learner's value function, once per episode: one `log_*` function per entity path.

Drawn from the agent's `value_snapshot()` (see `replay.snapshot`) in the state
plane's pixels, so the car's state and the source instances lie on top of it.
The images (value, status per action) wait with their episodes' batch and go
in one `send_columns` call per entity (`PlaneImages`); the small rest is
logged at once.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from pipeline.tasks.spec import TaskSpec
from replay.episode import EpisodeLog, set_time
from replay.scene import ACTION_COLORS, CAR_LIFT, Plane, is_3d, on_mountain
from replay.snapshot import ValueSnapshot, slice_plane


@functools.cache
def _viridis() -> np.ndarray:
    """(256, 3) uint8: the viridis colormap as a lookup table (matplotlib's call is slow per image)."""
    from matplotlib import colormaps

    return (colormaps["viridis"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def colorize(values: np.ndarray) -> np.ndarray:
    """(h, w) floats -> (h, w, 3) uint8 on the viridis colormap, scaled to their own range."""
    lo, hi = float(np.min(values)), float(np.max(values))
    unit = (values - lo) / (hi - lo) if hi > lo else np.zeros_like(values)
    return _viridis()[np.rint(unit * 255).astype(np.intp)]


@dataclass(frozen=True)
class PlaneImages:
    """One episode's value image and status maps, drawn at its first step."""

    episode: int
    """Episode index (the `episode` timeline)."""
    step: int
    """The episode's first global step (the `step` timeline)."""
    value: np.ndarray
    """(h, w, 3) uint8: V = max over actions of Q, viridis, low to high."""
    status: np.ndarray
    """(h, w, n_actions) uint8 status class ids (`replay.snapshot.STATUS_CLASSES`)."""


def _indexes(batch: Sequence[PlaneImages]) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("episode", sequence=[b.episode for b in batch]),
        rr.TimeColumn("step", sequence=[b.step for b in batch]),
    ]


def log_value(rec: rr.RecordingStream, batch: Sequence[PlaneImages]) -> None:
    """`plane/value`: V = max over actions of Q in the state plane (viridis, low to high)."""
    h, w, _ = batch[0].value.shape
    fmt = rr.components.ImageFormat(width=w, height=h, color_model="RGB", channel_datatype="U8")
    buffers = np.stack([b.value for b in batch]).reshape(len(batch), -1)
    columns = rr.Image.columns(buffer=buffers, format=[fmt] * len(batch), draw_order=[-10.0] * len(batch))
    rec.send_columns("plane/value", indexes=_indexes(batch), columns=columns)


def log_value_range(rec: rr.RecordingStream, v: np.ndarray, ep: EpisodeLog) -> None:
    """`plane/value/range`: what the image's darkest and brightest colours stand for."""
    set_time(rec, ep.episode, ep.first_step)
    rec.log("plane/value/range", rr.TextDocument(f"V from {v.min():.4g} (dark) to {v.max():.4g} (bright)"))


def log_status(rec: rr.RecordingStream, task: TaskSpec, batch: Sequence[PlaneImages]) -> None:
    """`status/<action>`: which (x, a) are known, optimistic or filled by source instances."""
    h, w, _ = batch[0].status.shape
    fmt = rr.components.ImageFormat(width=w, height=h, channel_datatype="U8")
    stacked = np.stack([b.status for b in batch])  # (n, h, w, n_actions)
    for a, name in enumerate(task.action_names):
        buffers = np.ascontiguousarray(stacked[..., a]).reshape(len(batch), -1)
        columns = rr.SegmentationImage.columns(buffer=buffers, format=[fmt] * len(batch))
        rec.send_columns(f"status/{name}", indexes=_indexes(batch), columns=columns)


def log_plane_images(rec: rr.RecordingStream, task: TaskSpec, batch: Sequence[PlaneImages]) -> None:
    """The images of a batch of episodes (none: nothing), one bulk call per entity."""
    if batch:
        log_value(rec, batch)
        log_status(rec, task, batch)


def log_status_fractions(rec: rr.RecordingStream, snap: ValueSnapshot, ep: EpisodeLog) -> None:
    """`agent/known_fraction` and `agent/source_fraction`: over the whole grid, every action.

    A fraction the agent already reports in its episode statistics (Fitted R-MAX's
    `known_fraction`) is logged by `episode.log_stats` only, not twice.
    """
    known = np.asarray(snap.known, dtype=bool)
    source = known & np.asarray(snap.from_source, dtype=bool)
    indexes = [
        rr.TimeColumn("episode", sequence=[ep.episode]),
        rr.TimeColumn("step", sequence=[ep.last_step]),
    ]
    for name, value in (("known_fraction", known.mean()), ("source_fraction", source.mean())):
        if name in ep.stats:
            continue
        path = f"agent/{name}"
        rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=[float(value)]))


def log_plane_sources(rec: rr.RecordingStream, plane: Plane, snap: ValueSnapshot, ep: EpisodeLog) -> None:
    """`plane/sources`: the source instances used this episode, in the target's state plane."""
    set_time(rec, ep.episode, ep.first_step)
    actions = np.asarray(snap.source_actions, dtype=np.int64)
    points = plane.pixels(snap.source_states) if len(actions) else np.zeros((0, 2))
    rec.log(
        "plane/sources",
        rr.Points2D(points, colors=ACTION_COLORS[actions % len(ACTION_COLORS)], radii=0.8, draw_order=48.0),
    )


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


def log_snapshot(
    rec: rr.RecordingStream, task: TaskSpec, plane: Plane, snap: ValueSnapshot, ep: EpisodeLog
) -> PlaneImages:
    """Log what the value snapshot shows for one episode; return its images for `log_plane_images`."""
    u_values, v_values = plane.pixel_centres()
    v, status = slice_plane(snap, plane.u, plane.v, u_values, v_values)
    log_value_range(rec, v, ep)
    log_status_fractions(rec, snap, ep)
    log_plane_sources(rec, plane, snap, ep)
    log_mountain_sources(rec, task, snap, ep)
    return PlaneImages(ep.episode, ep.first_step, colorize(v), status)
