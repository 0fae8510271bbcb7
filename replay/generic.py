"""The generic view: a recording of any task from its `TaskSpec` alone, no task-specific code.

Every task that is not of the Mountain Car family gets this view
(`replay.views.view_for`). It shows, by the spec's names:

- `variables/<name>`: each state variable along the run, one scalar time
  series per variable (one row per step);
- `projections/<u>/<v>`: the visited states in the 2-D projection on the pair
  of variables (u, v), in pixels of a square (`replay.plane.Plane`, `u` to the
  right, `v` upwards, each variable's range edge to edge): `state` the state
  at every step, coloured by the action taken there; `trajectory` each
  episode's path (broken where a wrapping variable wraps); `axes` the frame
  with the ranges; `goal` the stated goal's thresholds, if any. Which pairs
  (`projection_pairs`): every pair when the task has at most 4 variables (1, 3
  or 6 projections), each consecutive pair (d - 1 projections) when it has
  more; a task of one variable has no projection;
- `action`: the action at every step, by name: `action/index` its index as a
  time series (step-wise), `action/taken` a point at the action's slot of a
  row of every action (`action/all`), named and coloured by the annotation
  context on `action` (the visited states under `projections` use the same
  classes);
- `reward`: the reward of every step;
- `value` (an agent with `value_snapshot()`, `replay.snapshot`): V = max_a Q
  at each visited state, read at the nearest grid point of the snapshot taken
  at the end of the episode; and in every projection `value` the V image with
  the other variables held at the middle of their ranges, `value/range` its
  scale, `sources` the source instances used;
- `episode/*`, `agent/*`, `guard/*`, `run/info`: as in every view
  (`replay.timeline`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.tasks.spec import TaskSpec
from replay.plane import Plane, action_classes, log_plane_axes, log_plane_goal
from replay.snapshot import ValueSnapshot, slice_plane, values_at
from replay.timeline import EpisodeLog, Episodes, log_per_episode, log_run_info
from replay.value import (
    PlaneImages,
    colorize,
    log_plane_sources,
    log_status_fractions,
    log_value,
    log_value_range,
)

ALL_PAIRS_UP_TO = 4
"""A task with at most this many variables gets every pair as a projection; more, each consecutive pair."""


def projection_pairs(task: TaskSpec) -> list[tuple[str, str]]:
    """The pairs of variables the generic view projects the visited states on (see the module docstring)."""
    names = task.variable_names
    if len(names) <= ALL_PAIRS_UP_TO:
        return list(itertools.combinations(names, 2))
    return list(itertools.pairwise(names))


def variable_path(name: str) -> str:
    return f"variables/{rr.escape_entity_path_part(name)}"


def projection_path(plane: Plane) -> str:
    return f"projections/{rr.escape_entity_path_part(plane.u)}/{rr.escape_entity_path_part(plane.v)}"


def trajectory_strips(plane: Plane, eps: Episodes) -> tuple[list[np.ndarray], list[int]]:
    """Each episode's path in the plane's pixels, cut where a wrapping variable of the plane wraps.

    Returns the pieces of every episode, one after the other, and how many pieces each episode has.
    """
    paths = eps.trajectories
    lengths = [e.steps + 1 for e in eps.logs]
    starts = np.cumsum(lengths)[:-1]
    jump = np.zeros(max(len(paths) - 1, 0), dtype=bool)  # row i -> i + 1 wraps
    for name in (plane.u, plane.v):
        var = plane.task.variables[plane.task.index(name)]
        if var.period is not None:
            jump |= np.abs(np.diff(paths[:, plane.task.index(name)])) > var.period / 2
    jump[starts - 1] = False  # from one episode to the next: cut anyway
    wraps = np.flatnonzero(jump) + 1
    pieces = np.split(plane.pixels(paths), np.union1d(starts, wraps))
    counts = 1 + np.bincount(np.searchsorted(starts, wraps, side="right"), minlength=len(lengths))
    return pieces, [int(c) for c in counts]


@dataclass(frozen=True)
class _StateValues:
    """V at every state of one episode, from the snapshot taken at its end."""

    ep: EpisodeLog
    values: np.ndarray


class GenericView:
    """Draws any task's run from its spec: variables, projections, action, reward, value."""

    def __init__(self, task: TaskSpec, plane_size: int = 100) -> None:
        self.task = task
        self.planes = [Plane(task, u, v, plane_size) for u, v in projection_pairs(task)]
        self.rest = {v.name: (v.low + v.high) / 2 for v in task.variables}
        """Where a projection's value image holds the variables off its axes: the middle of their ranges."""
        self._images: dict[str, list[PlaneImages]] = {}
        self._values: list[_StateValues] = []

    # --- the layout ---------------------------------------------------------
    def blueprint(self, value_views: bool) -> rrb.Blueprint:
        """Time series on the left (variables; action, reward, value; per episode); projections right."""
        small: list[rrb.View] = [
            rrb.TimeSeriesView(origin="action/index", name="Action (index)"),
            rrb.TimeSeriesView(origin="reward", name="Reward"),
        ]
        if value_views:
            small.append(rrb.TimeSeriesView(origin="value", name="Value V at the state"))
        left = rrb.Vertical(
            rrb.TimeSeriesView(origin="variables", name="State variables"),
            rrb.Horizontal(*small),
            rrb.TimeSeriesView(origin="episode", name="Per episode"),
            rrb.Tabs(
                rrb.TimeSeriesView(origin="agent", name="Agent"),
                rrb.TimeSeriesView(origin="guard", name="Transfer guard"),
                rrb.TextDocumentView(origin="run"),
            ),
            row_shares=[3, 2, 2, 1],
        )
        suffix = ": visited states" + (", value" if value_views else "")
        views: list[rrb.View] = [
            rrb.Spatial2DView(origin=projection_path(p), name=f"{p.u} x {p.v}{suffix}") for p in self.planes
        ]
        views.append(rrb.Spatial2DView(origin="action", name="Action"))
        right = rrb.Grid(*views, grid_columns=1 if len(views) <= 2 else 2, name="Projections")
        return rrb.Blueprint(
            rrb.Horizontal(left, right, column_shares=[1, 1]),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(timeline="step"),
        )

    # --- static ------------------------------------------------------------
    def log_static(self, rec: rr.RecordingStream, description: str) -> None:
        task = self.task
        log_run_info(rec, task, description)
        for name in task.variable_names:
            rec.log(variable_path(name), rr.SeriesLines(names=[name]), static=True)
        rec.log("reward", rr.SeriesLines(names=["reward"]), static=True)
        rec.log("value", rr.SeriesLines(names=["V"]), static=True)
        rec.log(
            "action/index",
            rr.SeriesLines(names=["action"], interpolation_mode=rr.components.InterpolationMode.StepAfter),
            static=True,
        )
        classes = action_classes(task)
        rec.log("action", rr.AnnotationContext(classes), static=True)
        slots = np.column_stack([np.arange(task.n_actions), np.zeros(task.n_actions)]).astype(np.float32)
        rec.log(
            "action/all",
            rr.Points2D(slots, class_ids=np.arange(task.n_actions), radii=0.1, show_labels=True),
            static=True,
        )
        rec.log("action/taken", rr.Points2D.from_fields(radii=[0.3], draw_order=50.0), static=True)
        rec.log("projections", rr.AnnotationContext(classes), static=True)
        for plane in self.planes:
            path = projection_path(plane)
            log_plane_axes(rec, plane, path)
            log_plane_goal(rec, plane, path)
            rec.log(f"{path}/state", rr.Points2D.from_fields(radii=[1.5], draw_order=50.0), static=True)
            rec.log(f"{path}/trajectory", rr.LineStrips2D.from_fields(radii=[0.4]), static=True)

    # --- the agent's value -----------------------------------------------------
    def add_snapshot(self, rec: rr.RecordingStream, snap: ValueSnapshot, ep: EpisodeLog) -> None:
        """Log the small part of one episode's value snapshot now; its images and values go with the batch."""
        log_status_fractions(rec, snap, ep)
        self._values.append(_StateValues(ep, values_at(snap, self.task, ep.states)))
        for plane in self.planes:
            path = projection_path(plane)
            u_values, v_values = plane.pixel_centres()
            v, _ = slice_plane(snap, plane.u, plane.v, u_values, v_values, self.rest)
            log_value_range(rec, v, ep, f"{path}/value/range")
            log_plane_sources(rec, plane, snap, ep, f"{path}/sources")
            self._images.setdefault(path, []).append(PlaneImages(ep.episode, ep.first_step, colorize(v)))

    # --- a batch of episodes ------------------------------------------------------
    def send(self, rec: rr.RecordingStream, eps: Episodes) -> None:
        """Everything a batch of finished episodes (and their snapshots) shows: one bulk call per entity."""
        if len(eps):
            self._log_steps(rec, eps)
            for plane in self.planes:
                self._log_projection(rec, plane, eps)
            log_per_episode(rec, eps)
        if self._values:
            with_values = Episodes([v.ep for v in self._values])
            values = np.concatenate([v.values for v in self._values])
            columns = rr.Scalars.columns(scalars=values)
            rec.send_columns("value", indexes=with_values.per_step(), columns=columns)
        for path, batch in self._images.items():
            log_value(rec, batch, f"{path}/value")
        self._images, self._values = {}, []

    def _log_steps(self, rec: rr.RecordingStream, eps: Episodes) -> None:
        """`variables/<name>`, `action/index`, `action/taken` and `reward`: one row per step."""
        for i, name in enumerate(self.task.variable_names):
            columns = rr.Scalars.columns(scalars=eps.states[:, i])
            rec.send_columns(variable_path(name), indexes=eps.per_step(), columns=columns)
        actions = eps.actions
        columns = rr.Scalars.columns(scalars=actions.astype(np.float64))
        rec.send_columns("action/index", indexes=eps.per_step(), columns=columns)
        slots = np.column_stack([actions, np.zeros(len(actions))])
        columns = rr.Points2D.columns(positions=slots, class_ids=actions)
        rec.send_columns("action/taken", indexes=eps.per_step(), columns=columns)
        rewards = np.concatenate([e.rewards for e in eps.logs])
        rec.send_columns("reward", indexes=eps.per_step(), columns=rr.Scalars.columns(scalars=rewards))

    def _log_projection(self, rec: rr.RecordingStream, plane: Plane, eps: Episodes) -> None:
        """`<projection>/state` each step (class id: the action) and `<projection>/trajectory` per episode."""
        path = projection_path(plane)
        columns = rr.Points2D.columns(positions=plane.pixels(eps.states), class_ids=eps.actions)
        rec.send_columns(f"{path}/state", indexes=eps.per_step(), columns=columns)
        pieces, counts = trajectory_strips(plane, eps)
        columns = rr.LineStrips2D.columns(strips=pieces).partition(counts)
        rec.send_columns(f"{path}/trajectory", indexes=eps.per_episode(at_end=False), columns=columns)
