"""The default layout of a timbrel recording in the rerun viewer."""

from __future__ import annotations

import rerun.blueprint as rrb

from pipeline.tasks.spec import TaskSpec
from replay.scene import Plane, is_3d


def default_blueprint(task: TaskSpec, plane: Plane) -> rrb.Blueprint:
    """Mountain and per-episode plots on the left; state plane and (x, a) status maps on the right."""
    mountain: rrb.View = (
        rrb.Spatial3DView(origin="mountain", name="Mountain (car, action, trajectory, goal)")
        if is_3d(task)
        else rrb.Spatial2DView(origin="mountain", name="Mountain (car, action, trajectory, goal)")
    )
    status = [
        rrb.Spatial2DView(origin=f"status/{name}", name=f"{name}: status") for name in task.action_names
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                mountain,
                rrb.TimeSeriesView(origin="episode", name="Per episode"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="agent", name="Agent"), rrb.TextDocumentView(origin="run")
                ),
                row_shares=[3, 2, 1],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="plane", name=f"Value over {plane.u} x {plane.v}"),
                rrb.Grid(*status, grid_columns=min(3, len(status)), name="Known / optimistic / source"),
                row_shares=[3, 2],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="step"),
        collapse_panels=False,
    )
