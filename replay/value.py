"""A learner's value function, once per episode, in a state plane: one `log_*` function per entity.

Drawn from the agent's `value_snapshot()` (see `replay.snapshot`) in a state
plane's pixels (`replay.plane.Plane`), so the state and the source instances
lie on top of it. The images (value, status per action) wait with their
episodes' batch and go in one `send_columns` call per entity (`PlaneImages`);
the small rest is logged at once. Every view uses these: the Mountain Car view
in its one plane (`plane/...`), the generic view in each projection.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from pipeline.tasks.spec import TaskSpec
from replay.plane import ACTION_COLORS, Plane
from replay.snapshot import ValueSnapshot
from replay.timeline import EpisodeLog, set_time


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
    status: np.ndarray | None = None
    """(h, w, n_actions) uint8 status class ids (`replay.snapshot.STATUS_CLASSES`); None: not drawn."""


def _indexes(batch: Sequence[PlaneImages]) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("episode", sequence=[b.episode for b in batch]),
        rr.TimeColumn("step", sequence=[b.step for b in batch]),
    ]


def log_value(rec: rr.RecordingStream, batch: Sequence[PlaneImages], path: str = "plane/value") -> None:
    """`plane/value` (or `path`): V = max over actions of Q in the state plane (viridis, low to high)."""
    h, w, _ = batch[0].value.shape
    fmt = rr.components.ImageFormat(width=w, height=h, color_model="RGB", channel_datatype="U8")
    buffers = np.stack([b.value for b in batch]).reshape(len(batch), -1)
    columns = rr.Image.columns(buffer=buffers, format=[fmt] * len(batch), draw_order=[-10.0] * len(batch))
    rec.send_columns(path, indexes=_indexes(batch), columns=columns)


def log_value_range(
    rec: rr.RecordingStream, v: np.ndarray, ep: EpisodeLog, path: str = "plane/value/range"
) -> None:
    """`plane/value/range` (or `path`): what the image's darkest and brightest colours stand for."""
    set_time(rec, ep.episode, ep.first_step)
    rec.log(path, rr.TextDocument(f"V from {v.min():.4g} (dark) to {v.max():.4g} (bright)"))


def log_status(rec: rr.RecordingStream, task: TaskSpec, batch: Sequence[PlaneImages]) -> None:
    """`status/<action>`: which (x, a) are known, optimistic or filled by source instances."""
    statuses = [b.status for b in batch if b.status is not None]
    if len(statuses) != len(batch):
        raise ValueError("log_status: every image of the batch needs its status map")
    h, w, _ = statuses[0].shape
    fmt = rr.components.ImageFormat(width=w, height=h, channel_datatype="U8")
    stacked = np.stack(statuses)  # (n, h, w, n_actions)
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


def log_plane_sources(
    rec: rr.RecordingStream, plane: Plane, snap: ValueSnapshot, ep: EpisodeLog, path: str = "plane/sources"
) -> None:
    """`plane/sources` (or `path`): the source instances used this episode, in the target's state plane."""
    set_time(rec, ep.episode, ep.first_step)
    actions = np.asarray(snap.source_actions, dtype=np.int64)
    points = plane.pixels(snap.source_states) if len(actions) else np.zeros((0, 2))
    rec.log(
        path,
        rr.Points2D(points, colors=ACTION_COLORS[actions % len(ACTION_COLORS)], radii=0.8, draw_order=48.0),
    )
