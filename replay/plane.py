"""A 2-D slice of a task's state space drawn in pixels, for any task: the state plane of every view.

`Plane(task, u, v)` maps raw states onto a square of `size` pixels by the two
variables' ranges (`TaskSpec.scale`), `u` to the right and `v` upwards. The
Mountain Car scenes draw one (`replay.scene.mountain_plane`); the generic view
draws one per projection (`replay.generic`). Nothing here knows any task.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr

from pipeline.tasks.spec import TaskSpec

ACTION_COLORS = np.array(
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]],
    dtype=np.uint8,
)
"""One colour per action index (cycled), shared by arrows, visited states and source instances."""

GOAL_COLOR = (230, 40, 40)


def action_classes(task: TaskSpec) -> list[tuple[int, str, tuple[int, int, int]]]:
    """Class id (the action index), name and colour of every action: an annotation context's classes."""
    return [
        (i, name, tuple(int(c) for c in ACTION_COLORS[i % len(ACTION_COLORS)]))  # type: ignore[misc]
        for i, name in enumerate(task.action_names)
    ]


@dataclass(frozen=True)
class Plane:
    """A 2D slice of the state space drawn in pixels: `u` to the right, `v` upwards."""

    task: TaskSpec
    """The task whose variables the axes are."""
    u: str
    """Variable on the horizontal axis."""
    v: str
    """Variable on the vertical axis (growing upwards)."""
    size: int = 100
    """Pixels per side."""

    def pixels(self, states: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) of raw states (n, d)."""
        states = np.atleast_2d(states)
        unit = self.task.scale(states)
        return np.stack(
            [
                unit[:, self.task.index(self.u)] * self.size,
                (1.0 - unit[:, self.task.index(self.v)]) * self.size,
            ],
            axis=1,
        )

    def pixel_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Raw coordinates of the pixel centres: `u` left to right, `v` top to bottom."""
        centres = (np.arange(self.size) + 0.5) / self.size
        u = self.task.variables[self.task.index(self.u)]
        v = self.task.variables[self.task.index(self.v)]
        return u.low + centres * u.span, v.high - centres * v.span


def goal_segments(task: TaskSpec, names: tuple[str, ...]) -> list[np.ndarray]:
    """Raw states along the boundary of the stated goal region, one array per threshold among `names`."""
    if task.goal is None:
        return []
    thresholds = dict(task.goal)
    segments = []
    for name, threshold in task.goal:
        if name not in names:
            continue
        for other in (n for n in names if n != name):
            var = task.variables[task.index(other)]
            start = thresholds.get(other, var.low)
            states = np.zeros((50, task.n_dims))
            states[:, task.index(name)] = threshold
            states[:, task.index(other)] = np.linspace(start, var.high, 50)
            segments.append(states)
    return segments


def log_plane_goal(rec: rr.RecordingStream, plane: Plane, path: str = "plane") -> None:
    """`<path>/goal`: where the goal thresholds cut the state plane, static (nothing without a goal)."""
    strips = [plane.pixels(s) for s in goal_segments(plane.task, (plane.u, plane.v))]
    if strips:
        rec.log(f"{path}/goal", rr.LineStrips2D(strips, colors=[GOAL_COLOR], draw_order=40.0), static=True)


def log_plane_axes(rec: rr.RecordingStream, plane: Plane, path: str = "plane") -> None:
    """`<path>/axes`: the frame of the plane with its variables' ranges as labels, static."""
    s = float(plane.size)
    u = plane.task.variables[plane.task.index(plane.u)]
    v = plane.task.variables[plane.task.index(plane.v)]
    frame = np.array([[0, 0], [s, 0], [s, s], [0, s], [0, 0]])
    rec.log(f"{path}/axes", rr.LineStrips2D([frame], colors=[(200, 200, 200)], draw_order=35.0), static=True)
    ticks = np.array([[0, s], [s, s], [0, 0]])
    labels = [f"{u.name}={u.low:g}, {v.name}={v.low:g}", f"{u.name}={u.high:g}", f"{v.name}={v.high:g}"]
    rec.log(f"{path}/axes/ticks", rr.Points2D(ticks, labels=labels, radii=0.5, show_labels=True), static=True)
