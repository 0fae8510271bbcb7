"""The default layout of a timbrel recording in the rerun viewer."""

from __future__ import annotations

import rerun.blueprint as rrb

from pipeline.tasks.spec import TaskSpec
from replay.scene import Plane, is_3d


def default_blueprint(task: TaskSpec, plane: Plane, value_views: bool = False) -> rrb.Blueprint:
    """Mountain and per-episode plots on the left; the state plane (and the status maps) on the right.

    `value_views`: lay out the value function's status map per action (the
    agent has `value_snapshot()`); without it the state plane shows the car only.
    """
    name = "Mountain: car, action, trajectory, goal"
    mountain: rrb.View = rrb.Spatial2DView(origin="mountain", name=name)
    if is_3d(task):
        eye = rrb.EyeControls3D(position=(2.6, -3.4, 3.2), look_target=(-0.3, -0.3, -0.4), eye_up=(0, 0, 1))
        mountain = rrb.Spatial3DView(origin="mountain", name=name, eye_controls=eye)
    plane_view = rrb.Spatial2DView(
        origin="plane",
        name=f"State plane ({plane.u}, {plane.v})" + (": value, sources" if value_views else ""),
    )
    right: rrb.Container | rrb.View = plane_view
    if value_views:
        status = [rrb.Spatial2DView(origin=f"status/{a}", name=f"{a}: status") for a in task.action_names]
        grid = rrb.Grid(*status, grid_columns=min(3, len(status)), name="Known / optimistic / source")
        right = rrb.Vertical(plane_view, grid, row_shares=[3, 2])
    left = rrb.Vertical(
        mountain,
        rrb.TimeSeriesView(origin="episode", name="Per episode"),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="agent", name="Agent"),
            rrb.TimeSeriesView(origin="guard", name="Transfer guard"),
            rrb.TextDocumentView(origin="run"),
        ),
        row_shares=[3, 2, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="step"),
    )
