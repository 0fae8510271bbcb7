"""Which view draws a task: the Mountain Car scenes for that family, the generic view for every other.

A view is what the logger (`replay.logger.RerunLogger`) hands the drawing to:
its default layout (`blueprint`), the static entities (`log_static`), the
agent's value snapshot of one episode (`add_snapshot`, whose images wait for
their batch) and a batch of finished episodes (`send`). `view_for(task)`
chooses by `task.family`: a task of the `mountain-car` family whose physics
timbrel knows (`pipeline.tasks.mountain_car.PHYSICS`) gets the car on its
mountain and its state plane (`MountainCarView`); any other task, built in or
a user's, the generic view (`replay.generic.GenericView`), which reads nothing
but the task's spec.
"""

from __future__ import annotations

from typing import Protocol

import rerun as rr
import rerun.blueprint as rrb

from pipeline.tasks.mountain_car import PHYSICS
from pipeline.tasks.spec import TaskSpec
from replay import episode, scene
from replay.blueprint import default_blueprint
from replay.generic import GenericView
from replay.plane import log_plane_axes, log_plane_goal
from replay.snapshot import ValueSnapshot, slice_plane
from replay.timeline import EpisodeLog, Episodes, log_run_info
from replay.value import (
    PlaneImages,
    colorize,
    log_plane_images,
    log_plane_sources,
    log_status_fractions,
    log_value_range,
)

MOUNTAIN_CAR = "mountain-car"
"""The family whose tasks get the Mountain Car scenes."""


class View(Protocol):
    """How a recording draws its task (see the module docstring)."""

    def blueprint(self, value_views: bool) -> rrb.Blueprint: ...
    def log_static(self, rec: rr.RecordingStream, description: str) -> None: ...
    def add_snapshot(self, rec: rr.RecordingStream, snap: ValueSnapshot, ep: EpisodeLog) -> None: ...
    def send(self, rec: rr.RecordingStream, eps: Episodes) -> None: ...


class MountainCarView:
    """The car on its mountain (`mountain/...`) and in its state plane (`plane/...`), with status maps."""

    def __init__(self, task: TaskSpec, plane_size: int = 100) -> None:
        self.task = task
        self.plane = scene.mountain_plane(task, plane_size)
        self._images: list[PlaneImages] = []

    def blueprint(self, value_views: bool) -> rrb.Blueprint:
        return default_blueprint(self.task, self.plane, value_views)

    def log_static(self, rec: rr.RecordingStream, description: str) -> None:
        log_run_info(rec, self.task, description)
        scene.log_mountain(rec, self.task)
        scene.log_goal(rec, self.task)
        log_plane_axes(rec, self.plane)
        log_plane_goal(rec, self.plane)
        scene.log_styles(rec, self.task)
        scene.log_status_legend(rec)

    def add_snapshot(self, rec: rr.RecordingStream, snap: ValueSnapshot, ep: EpisodeLog) -> None:
        u_values, v_values = self.plane.pixel_centres()
        v, status = slice_plane(snap, self.plane.u, self.plane.v, u_values, v_values)
        log_value_range(rec, v, ep)
        log_status_fractions(rec, snap, ep)
        log_plane_sources(rec, self.plane, snap, ep)
        episode.log_mountain_sources(rec, self.task, snap, ep)
        self._images.append(PlaneImages(ep.episode, ep.first_step, colorize(v), status))

    def send(self, rec: rr.RecordingStream, eps: Episodes) -> None:
        episode.log_episodes(rec, self.task, self.plane, eps)
        log_plane_images(rec, self.task, self._images)
        self._images = []


def is_mountain_car(task: TaskSpec) -> bool:
    """Whether `task` gets the Mountain Car scenes: of that family, with physics timbrel knows."""
    return task.family == MOUNTAIN_CAR and task.id in PHYSICS


def view_for(task: TaskSpec, plane_size: int = 100) -> View:
    """The view that draws `task` (see the module docstring)."""
    if is_mountain_car(task):
        return MountainCarView(task, plane_size)
    return GenericView(task, plane_size)
