"""Transfer through a mapping found from data against the paper's Table 1 (docs/mappings.md).

`timbrel experiment mapping --episodes 20` runs, on mc3d at the paper's
parameters, TIMBREL from 100 mc2d-standard episodes through Table 1 and
through the mapping `timbrel mapping search` found (committed beside the
study's results; run it from the repository's root, where that path is).

`timbrel experiment mapping-auto` (12 trials x 50 episodes) runs, on mc3d at
the `original` preset, the same source through Table 1 and through the
mapping each trial searches from its own first episode, learnt alone
(`learn --mapping auto --mapping-episodes 1`; that episode is the trial's
first). Its report adds the mapping each trial chose (`analysis/auto_report.py`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.experiments.paper import Claim, Experiment
from pipeline.experiments.trials import Condition, SourceRecipe

FOUND = Path("datasets/results/mappings/found-mc2d-standard_to_mc3d.toml")
"""The mapping the search found from one mc3d episode (seed 0) and a 100-episode source (seed 1000)."""

TABLE_1 = "TIMBREL from 100 mc2d-standard episodes, Table 1"
FOUND_LABEL = "TIMBREL from 100 mc2d-standard episodes, found mapping"

_SOURCE = SourceRecipe("mc2d-standard", "fitted-rmax", 100)
_OPTIONS = {"transfer_guard": "none"}
_ORIGINAL = {"preset": "original", "transfer_guard": "none"}


def _mc3d(label: str, episodes: int, options: dict[str, str], **mapping: Any) -> Condition:
    """The paper's TIMBREL (no guard) on mc3d from `_SOURCE`, through `mapping` (default: Table 1)."""
    return Condition(
        label=label, task="mc3d", agent="fitted-rmax", episodes=episodes, source=_SOURCE, options=options,
        **mapping,
    )  # fmt: skip


def _not_worse(text: str, label: str, baseline: str) -> Claim:
    """Issue #36's goal for a mapping: not worse than Table 1 (one-sided Welch p >= 0.05)."""
    return Claim(f"(issue #36) {text} is not worse than Table 1 (one-sided Welch p >= 0.05)", "not_worse",
                 (label, baseline), 0.05, "p >= 0.05")  # fmt: skip


MAPPING = Experiment(
    name="mapping",
    title="TIMBREL through the found mapping vs Table 1, mc3d",
    conditions=(_mc3d(TABLE_1, 20, _OPTIONS), _mc3d(FOUND_LABEL, 20, _OPTIONS, mapping=FOUND)),
    baseline=TABLE_1,
    claims=(_not_worse("The found mapping", FOUND_LABEL, TABLE_1),),
    hidden=True,
)

AUTO_TABLE_1 = "TIMBREL from 100 mc2d-standard episodes, Table 1, original preset"
AUTO_LABEL = (
    "TIMBREL from 100 mc2d-standard episodes, mapping searched after 1 episode alone, original preset"
)

MAPPING_AUTO = Experiment(
    name="mapping-auto",
    title="TIMBREL, mapping searched from each trial's first episode, vs Table 1, mc3d, original preset",
    conditions=(
        _mc3d(AUTO_TABLE_1, 50, _ORIGINAL),
        _mc3d(AUTO_LABEL, 50, _ORIGINAL, mapping="auto", mapping_episodes=1),
    ),
    baseline=AUTO_TABLE_1,
    claims=(
        _not_worse(
            "learn --mapping auto over all episodes, its episode alone counted,", AUTO_LABEL, AUTO_TABLE_1
        ),
    ),
    hidden=True,
    analysis="mapping-auto",
)
"""Not run by the tests at this size: `timbrel experiment mapping-auto --workers 2` (the issue's number)."""
