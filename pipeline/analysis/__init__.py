"""Analysis of finished trials: statistics, learning-curve plots and the generated reports.

`ANALYSES` maps an experiment's `analysis` key to the function that writes its outputs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from pipeline.analysis.auto_report import analyse_auto
from pipeline.analysis.report import analyse
from pipeline.analysis.sensitivity import analyse_sensitivity
from pipeline.experiments.paper import Experiment
from pipeline.experiments.trials import Condition

Analysis = Callable[[Experiment, Path, tuple[Condition, ...], int], Path]
ANALYSES: dict[str, Analysis] = {
    "figure": analyse,
    "sensitivity": analyse_sensitivity,
    "mapping-auto": analyse_auto,
}
"""How each kind of experiment is analysed; each returns the path of its report.md."""
