"""The static part of a recording: the mountain, the goal, the state plane and the legends.

Every entity path has its own `log_*` function. Two spaces are drawn:

- `mountain`: the car on the mountain. 2D tasks draw the curve `sin(3x)` in a
  2D view (rerun's 2D views point y down, so heights are negated); 3D tasks
  draw the surface `sin(3x) + sin(3y)` as a mesh, z up.
- `plane`: a 2D slice of the state space in pixels, where the value function,
  the car's state and the source instances are drawn together: position x
  velocity for 2D tasks, the two positions (at zero velocity) for 3D tasks.

Variables are found by name and unit from the `TaskSpec`, never by their
position in the state vector.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from pipeline.tasks.physics import height
from pipeline.tasks.spec import TaskSpec
from replay.plane import GOAL_COLOR, Plane, action_classes, goal_segments, log_plane_axes, log_plane_goal
from replay.snapshot import STATUS_CLASSES

__all__ = ["Plane", "log_plane_axes", "log_plane_goal", "mountain_plane"]

MOUNTAIN_COLOR = (120, 120, 120)
CAR_RADIUS = 0.04
CAR_LIFT = 0.05
"""Height of the car's centre above the 3D surface, so that it is not hidden in the mesh."""
ARROW_LENGTH = 0.2
"""Length of the action arrow per unit of push, in mountain units."""


def position_names(task: TaskSpec) -> tuple[str, ...]:
    """Names of the spatial (position) variables, in task order."""
    return tuple(v.name for v in task.variables if v.unit == "position")


def velocity_names(task: TaskSpec) -> tuple[str, ...]:
    """Names of the velocity variables, in task order (the n-th belongs to the n-th position)."""
    return tuple(v.name for v in task.variables if v.unit == "position/step")


def is_3d(task: TaskSpec) -> bool:
    return len(position_names(task)) >= 2


def on_mountain(task: TaskSpec, states: np.ndarray, lift: float = 0.0) -> np.ndarray:
    """Points on the mountain for raw states (n, d): (n, 2) in 2D, (n, 3) in 3D."""
    states = np.atleast_2d(states)
    positions = np.stack([states[:, task.index(n)] for n in position_names(task)], axis=1)
    h = height(positions).sum(axis=1) + lift
    if positions.shape[1] == 1:
        return np.stack([positions[:, 0], -h], axis=1)
    return np.column_stack([positions[:, :2], h])


def mountain_plane(task: TaskSpec, size: int = 100) -> Plane:
    """The state plane of a Mountain Car task: position x velocity in 2D; the first two positions
    (velocities at zero) in 3D."""
    if is_3d(task):
        u, v = position_names(task)[:2]
    else:
        u, v = position_names(task)[0], velocity_names(task)[0]
    return Plane(task, u, v, size)


def log_mountain(rec: rr.RecordingStream, task: TaskSpec) -> None:
    """`mountain`: the curve (2D) or the surface mesh (3D), static."""
    if not is_3d(task):
        xs = np.linspace(task.low[0], task.high[0], 200)
        states = np.zeros((xs.size, task.n_dims))
        states[:, task.index(position_names(task)[0])] = xs
        rec.log(
            "mountain", rr.LineStrips2D([on_mountain(task, states)], colors=[MOUNTAIN_COLOR]), static=True
        )
        return
    rec.log("mountain", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("mountain", _surface_mesh(task), static=True)


def _surface_mesh(task: TaskSpec, n: int = 60) -> rr.Mesh3D:
    xname, yname = position_names(task)[:2]
    xs = np.linspace(task.variables[task.index(xname)].low, task.variables[task.index(xname)].high, n)
    ys = np.linspace(task.variables[task.index(yname)].low, task.variables[task.index(yname)].high, n)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    z = height(gx) + height(gy)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    triangles = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    shade = ((z.ravel() - z.min()) / np.ptp(z) * 150 + 70).astype(np.uint8)
    colors = np.column_stack([shade // 2, shade, shade // 2 + 40])
    return rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles, vertex_colors=colors)


def log_goal(rec: rr.RecordingStream, task: TaskSpec) -> None:
    """`mountain/goal`: the goal line (2D) or the edges of the goal corner (3D), static."""
    if task.goal is None:
        rec.log("mountain/goal", rr.TextDocument("This task has no goal."), static=True)
        return
    if not is_3d(task):
        state = np.zeros((1, task.n_dims))
        state[0, task.index(task.goal[0][0])] = task.goal[0][1]
        x, y = on_mountain(task, state)[0]
        strip = np.array([[x, y - 0.4], [x, y + 0.4]])
        rec.log("mountain/goal", rr.LineStrips2D([strip], colors=[GOAL_COLOR], labels=["goal"]), static=True)
        return
    strips = [on_mountain(task, s, lift=0.01) for s in goal_segments(task, position_names(task)[:2])]
    rec.log("mountain/goal", rr.LineStrips3D(strips, colors=[GOAL_COLOR], radii=0.01), static=True)


def log_styles(rec: rr.RecordingStream, task: TaskSpec) -> None:
    """The look of the per-step entities, static, so that each step sends only its positions.

    `mountain/car` and `plane/car` get their radius; `mountain/action` gets an
    annotation context with every action's name and colour (class id = action index).
    """
    points = rr.Points3D if is_3d(task) else rr.Points2D
    rec.log("mountain/car", points.from_fields(radii=[CAR_RADIUS]), static=True)
    rec.log("plane/car", rr.Points2D.from_fields(radii=[1.5], draw_order=50.0), static=True)
    classes = action_classes(task)
    arrows = rr.Arrows3D if is_3d(task) else rr.Arrows2D
    rec.log("mountain/action", rr.AnnotationContext(classes), static=True)
    rec.log("mountain/action", arrows.from_fields(show_labels=True), static=True)


def log_status_legend(rec: rr.RecordingStream) -> None:
    """`status`: the classes of the known / optimistic / source map, for every action under it."""
    rec.log("status", rr.AnnotationContext(list(STATUS_CLASSES)), static=True)
