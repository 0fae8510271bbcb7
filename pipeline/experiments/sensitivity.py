"""`timbrel experiment sensitivity`: where TIMBREL pays, over the settings the paper names as future work.

A grid of target-learner settings (exploration threshold x breadth b on the
paper's 8/9 grid, plus the original C++ code's defaults); in each cell, 12
trials of 50 mc3d episodes without transfer and with TIMBREL from the
standard source (100 mc2d-standard episodes). The analysis
(`pipeline.analysis.sensitivity`) writes the transfer benefit per cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pipeline.experiments.paper import Experiment
from pipeline.experiments.trials import Condition, SourceRecipe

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
