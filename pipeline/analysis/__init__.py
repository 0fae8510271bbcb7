"""Analysis of finished trials: statistics, learning-curve plots and the generated reports.

`ANALYSES` maps an experiment's `analysis` key to the function that writes its outputs. It is
imported on first use, so that the light modules (`measure`, `stats`) do not bring in the
reports' plotting and statistics libraries.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pipeline.experiments.paper import Experiment
    from pipeline.experiments.trials import Condition

    Analysis = Callable[[Experiment, Path, tuple[Condition, ...], int], Path]
    ANALYSES: dict[str, Analysis]
    """How each kind of experiment is analysed; each returns the path of its report.md."""


def __getattr__(name: str) -> Any:
    if name == "ANALYSES":
        from pipeline.analysis.auto_report import analyse_auto
        from pipeline.analysis.report import analyse
        from pipeline.analysis.sensitivity import analyse_sensitivity

        return {"figure": analyse, "sensitivity": analyse_sensitivity, "mapping-auto": analyse_auto}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
