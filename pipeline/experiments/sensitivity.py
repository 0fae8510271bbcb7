"""`timbrel experiment sensitivity`: where TIMBREL pays, over the settings the paper names as future work.

A grid of target-learner settings (exploration threshold x breadth b on the
paper's 8/9 grid, plus the original C++ code's defaults); in each cell, 12
trials of 50 mc3d episodes without transfer and with TIMBREL from the
standard source (100 mc2d-standard episodes). The analysis
(`pipeline.analysis.sensitivity`) writes the transfer benefit per cell.

On any other task (`timbrel experiment sensitivity --task T`, `sensitivity_for`):
threshold x breadth around the task's own settings (its preset, for a new task
the `default` rule of `config.default_settings`), breadth in grid spacings of
that grid, without transfer, reported as a figure (curves, t-tests against the
task's own setting, success): for choosing settings on seeds apart from the
ones a user reports (`--seed`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pipeline.experiments.paper import Experiment
from pipeline.experiments.trials import Condition, SourceRecipe
from pipeline.tasks.spec import TaskSpec

THRESHOLDS = (1.0, 2.0, 4.0, 8.0)
"""Exploration thresholds of the map (the paper's: 1.0)."""
BREADTHS = (0.2, 0.4)
"""Breadths b of the map, on the paper's 8/9 grid (the paper's: 0.4)."""
EPISODES = 50
"""Target episodes per trial."""
SOURCE = SourceRecipe("mc2d-standard", "fitted-rmax", 100)
"""The standard source: 100 mc2d-standard episodes of Fitted R-MAX (its 2D preset)."""


@dataclass(frozen=True)
class Cell:
    """One setting of the map: the target learner's config fields."""

    name: str
    """Label prefix, e.g. `threshold 1, b 0.4`."""
    options: dict[str, Any]
    """Fitted R-MAX config fields (a preset included)."""
    threshold: float | None = None
    """Its place on the map's threshold axis; None: off the grid (the `original` preset)."""
    breadth: float | None = None
    """Its place on the breadth axis; None: off the grid."""

    def conditions(self) -> tuple[Condition, Condition]:
        """Its no-transfer and its TIMBREL condition."""
        plain = Condition(f"{self.name}: no transfer", "mc3d", "fitted-rmax", EPISODES, dict(self.options))
        return plain, Condition(
            f"{self.name}: TIMBREL", "mc3d", "fitted-rmax", EPISODES, dict(self.options), SOURCE
        )


CELLS: tuple[Cell, ...] = (
    *(
        Cell(f"threshold {t:g}, b {b:g}", {"threshold": t, "breadth": b}, t, b)
        for b in BREADTHS
        for t in THRESHOLDS
    ),
    Cell("original preset", {"preset": "original"}),
)
"""Every cell: the threshold x breadth grid, then the original C++ defaults."""

SENSITIVITY = Experiment(
    name="sensitivity",
    title="Sensitivity: TIMBREL's benefit over exploration threshold x breadth, mc3d",
    conditions=tuple(c for cell in CELLS for c in cell.conditions()),
    baseline=CELLS[0].conditions()[0].label,
    hidden=True,
    analysis="sensitivity",
)


TASK_THRESHOLDS = (0.5, 1.0, 2.0, 4.0)
"""Exploration thresholds of a task's map (`sensitivity_for`)."""
TASK_BREADTHS = (1.0, 2.0, 3.0)
"""Breadths of a task's map, in grid spacings of the task's grid (the `default` rule's: 2)."""
TASK_EPISODES = 100
"""Episodes per trial of a task's map (`--episodes` changes it)."""


def sensitivity_for(task: str | TaskSpec) -> Experiment:
    """The sensitivity experiment on `task` (a task id or file, as `--task` takes it): mc3d's is the
    paper's map with transfer (`SENSITIVITY`); any other task's is threshold x breadth without
    transfer, named `sensitivity-ID` (its own results folder), its baseline the task's own setting."""
    from pipeline import tasks
    from pipeline.agents.fitted_rmax.config import resolve_config

    spec = tasks.resolve(task)
    if spec.id == "mc3d":
        return SENSITIVITY
    cfg, preset = resolve_config(spec)
    wraps = [v.period is not None for v in spec.variables]
    spacing = min(1.0 / (n if w else n - 1) for n, w in zip(cfg.grid(spec), wraps, strict=True))
    name = task if isinstance(task, str) else spec.id
    conditions = tuple(
        Condition(
            f"threshold {t:g}, b {c:g} spacings",
            name,
            "fitted-rmax",
            TASK_EPISODES,
            {"threshold": t, "breadth": round(c * spacing, 6)},
        )
        for c in TASK_BREADTHS
        for t in TASK_THRESHOLDS
    )
    own = next(
        (
            x
            for x in conditions
            if x.options == {"threshold": cfg.threshold, "breadth": round(cfg.breadth, 6)}
        ),
        None,
    )
    if own is None:  # the task's preset is off the map: its own setting joins it as the baseline
        own = Condition(f"{preset} preset", name, "fitted-rmax", TASK_EPISODES, {})
        conditions = (own, *conditions)
    return Experiment(
        name=f"sensitivity-{spec.id}",
        title=f"Sensitivity on {spec.id}: threshold x breadth b (grid {cfg.grid(spec)}), no transfer",
        conditions=conditions,
        baseline=own.label,
        hidden=True,
    )
