"""Transfer through a mapping found from data against the paper's Table 1 (docs/mappings.md).

`timbrel experiment mapping --episodes 20` runs, on mc3d at the paper's
parameters, TIMBREL from 100 mc2d-standard episodes through Table 1 and
through the mapping `timbrel mapping search` found (committed beside the
study's results; run it from the repository's root, where that path is).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.experiments.paper import Claim, Experiment
from pipeline.experiments.trials import Condition, SourceRecipe

FOUND = Path("datasets/results/mappings/found-mc2d-standard_to_mc3d.toml")
"""The mapping the search found from one mc3d episode (seed 0) and a 100-episode source (seed 1000)."""

TABLE_1 = "TIMBREL from 100 mc2d-standard episodes, Table 1"
FOUND_LABEL = "TIMBREL from 100 mc2d-standard episodes, found mapping"

_SOURCE = SourceRecipe("mc2d-standard", "fitted-rmax", 100)
_OPTIONS = {"transfer_guard": "none"}

MAPPING = Experiment(
    name="mapping",
    title="TIMBREL through the found mapping vs Table 1, mc3d",
    conditions=(
        Condition(
            label=TABLE_1, task="mc3d", agent="fitted-rmax", episodes=20, source=_SOURCE, options=_OPTIONS
        ),
        Condition(
            label=FOUND_LABEL,
            task="mc3d",
            agent="fitted-rmax",
            episodes=20,
            source=_SOURCE,
            options=_OPTIONS,
            mapping=FOUND,
        ),
    ),
    baseline=TABLE_1,
    claims=(
        Claim(
            "(issue #36) The found mapping is not worse than Table 1 (one-sided Welch p >= 0.05)",
            "not_worse",
            (FOUND_LABEL, TABLE_1),
            0.05,
            "p >= 0.05",
        ),
    ),
    hidden=True,
)
