"""Results folders folded into one summary CSV: each transfer condition against its folder's baseline.

A reading of the paper (another merge, another threshold, another goal
handling...) is a results folder whose raw trials need not stay in the tree
once its numbers are known. `summarize` walks the given folders, finds every
condition folder (one holding `trial-k.json` done markers), pairs each
transfer condition with the condition without transfer beside it, and
writes one row per pair: the early means and Welch's p, the goal counts, the
settings and the commit the trials were run with, so that a row still says
how to rerun it after the trials are gone.

The means are of the task's measure (`measure.py`): steps per episode for the
paper's tasks (the columns of `HEADER`), return per episode for any other,
whose summary speaks of success, not of the goal (`SUCCESS_HEADER`). One CSV
holds one measure.
"""

from __future__ import annotations

import csv
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import scipy.stats

from pipeline.analysis import stats
from pipeline.analysis.measure import STEPS, Measure, common, measure_of
from pipeline.experiments.trials import marker_success

HEADER = [
    "folder",
    "condition",
    "episodes",
    "trials",
    "trials_none",
    "settings",
    "none_1_20",
    "transfer_1_20",
    "p_1_20",
    "none_11_20",
    "transfer_11_20",
    "none_last_10",
    "transfer_last_10",
    "goal_trials_none",
    "goal_trials_transfer",
    "first_goal_none",
    "first_goal_transfer",
    "commit",
]
"""The columns of the summary CSV, in order, where success is the goal (the paper's tasks)."""

GOAL_COLUMNS = {
    "goal_trials_none": "success_trials_none",
    "goal_trials_transfer": "success_trials_transfer",
    "first_goal_none": "first_success_none",
    "first_goal_transfer": "first_success_transfer",
}
SUCCESS_HEADER = [GOAL_COLUMNS.get(name, name) for name in HEADER]
"""The columns for any other task: the same, success by the task's rule for the goal."""


def header_for(measure: Measure) -> list[str]:
    """The summary's columns for conditions of `measure`."""
    return HEADER if measure.goal else SUCCESS_HEADER


@dataclass(frozen=True)
class Line:
    """The finished trials of one condition folder."""

    folder: Path
    condition: dict[str, Any]
    """The condition's fingerprint, from its first done marker."""
    values: np.ndarray
    """(trials, episodes) the measure per episode (steps, or return), NaN-padded."""
    first_successes: tuple[int | None, ...]
    """Per trial: the first successful episode (1-based), None if none."""
    settings: dict[str, Any]
    """The agent's parameters, from the first done marker."""
    commits: tuple[str, ...]
    """The distinct commits the trials were run with."""
    measure: Measure = STEPS
    """What `values` holds (`measure.py`)."""

    @property
    def transfers(self) -> bool:
        c = self.condition
        return c.get("source") is not None or c.get("source_dataset") is not None

    def mean(self, first: int, last: int) -> np.ndarray:
        """Per trial: the mean measure over episodes `first`-`last` (1-based, inclusive)."""
        return np.nanmean(self.values[:, first - 1 : last], axis=1)

    def last(self, n: int) -> np.ndarray:
        """Per trial: the mean measure over its last `n` episodes."""
        return np.array([np.mean(row[~np.isnan(row)][-n:]) for row in self.values])

    def success_trials(self) -> int:
        return sum(f is not None for f in self.first_successes)

    def median_first_success(self) -> float:
        """Median first successful episode (a trial that never succeeded counts as infinite)."""
        return stats.median_first_success(self.first_successes)


def read_line(folder: Path) -> Line:
    """Read every finished trial (table with a done marker) of a condition folder."""
    markers = [json.loads(p.read_text()) for p in sorted(folder.glob("trial-*.json"))]
    tables = [
        pq.read_table(folder / f"trial-{m['trial']:02d}.parquet", columns=["steps", "return"])
        for m in markers
    ]
    steps = [t.column("steps").to_numpy().astype(float) for t in tables]
    returns = [t.column("return").to_numpy().astype(float) for t in tables]
    first = markers[0]
    measure = measure_of(str(first["condition"]["task"]), steps, returns)
    firsts = tuple(marker_success(m)[1] for m in markers)
    commits = tuple(sorted({str(m.get("commit", "")) for m in markers}))
    values = stats.stack(steps if measure.column == "steps" else returns)
    return Line(folder, first["condition"], values, firsts, first["agent_params"], commits, measure)


def condition_folders(root: Path) -> list[Path]:
    """Every folder under `root` (itself included) that holds done markers, sorted."""
    found = {p.parent for p in root.rglob("trial-*.json")}
    return sorted(found)


def _changed(line: Line, base: Line) -> str:
    """What the transfer line's settings are, beyond the defaults every line shares: its options and index."""
    c = line.condition
    options = {**base.condition.get("options", {}), **c.get("options", {})}
    parts = [f"{k}={v}" for k, v in sorted(options.items())]
    parts += [f"{k}={v}" for k, v in sorted(c.get("index", {}).items())]
    if c.get("guard"):
        parts.append(f"guard={c['guard']}")
    if "jump_sweeps" in line.settings and "jump_sweeps" not in c.get("options", {}):
        parts.append(f"jump_sweeps={line.settings['jump_sweeps']:g}")  # absent: code from before the jump
    return "; ".join(parts)


def pair_row(root: Path, line: Line, base: Line) -> list[object]:
    """One CSV row: `line` (with transfer) against `base` (without), over the episodes both have."""
    episodes = min(line.values.shape[1], base.values.shape[1])
    early = [x.mean(1, min(20, episodes)) for x in (base, line)]
    p = np.nan
    if min(map(len, early)) > 1:
        with warnings.catch_warnings():  # identical per-trial means (a guard that switched transfer off)
            warnings.simplefilter("ignore", RuntimeWarning)
            p = scipy.stats.ttest_ind(early[1], early[0], equal_var=False).pvalue
    row: list[object] = [
        str(line.folder.parent.relative_to(root)),
        line.condition["label"],
        episodes,
        len(line.first_successes),
        len(base.first_successes),
        _changed(line, base),
        stats.fmt(early[0].mean()),
        stats.fmt(early[1].mean()),
        stats.fmt(float(p), ".4g"),
    ]
    row += [stats.fmt(x.mean(11, min(20, episodes)).mean()) for x in (base, line)]
    row += [stats.fmt(x.last(10).mean()) for x in (base, line)]
    row += [base.success_trials(), line.success_trials()]
    row += [stats.fmt(x.median_first_success(), "g") for x in (base, line)]
    row.append(" ".join(c[:10] for c in sorted(set(line.commits) | set(base.commits)) if c))
    return row


def summarize(folders: list[Path], root: Path) -> tuple[list[str], list[list[object]]]:
    """The columns and a row per transfer condition under `folders`, against the condition without
    transfer beside it.

    A folder whose conditions include no baseline (or more than one), or conditions measured apart
    (steps and return), is an error that names it.
    """
    rows: list[list[object]] = []
    measures: list[Measure] = []
    for top in folders:
        groups: dict[Path, list[Line]] = {}
        for folder in condition_folders(top):
            groups.setdefault(folder.parent, []).append(read_line(folder))
        for parent, lines in sorted(groups.items()):
            bases = [x for x in lines if not x.transfers]
            if len(bases) != 1:
                raise ValueError(f"{parent}: {len(bases)} conditions without transfer; need exactly one")
            measures.append(common([x.measure for x in lines], str(parent)))
            rows += [pair_row(root, x, bases[0]) for x in lines if x.transfers]
    return header_for(common(measures, ", ".join(map(str, folders)))), rows


def write_summary(rows: list[list[object]], path: Path, header: list[str] = HEADER) -> Path:
    """Write (or extend: rows of folders already in the file are replaced) the summary CSV."""
    kept: list[list[str]] = []
    if path.exists():
        with path.open(newline="") as f:
            old = list(csv.reader(f))
        if old and old[0] != header:
            raise ValueError(
                f"{path}: holds a summary of other columns ({', '.join(old[0][-5:-1])}...), of another "
                "task's measure; write this one to another --out"
            )
        new_folders = {r[0] for r in rows}
        kept = [r for r in old[1:] if r and r[0] not in new_folders]
    merged = sorted([*kept, *([str(v) for v in r] for r in rows)], key=lambda r: (r[0], r[1]))
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        csv.writer(f).writerows([header, *merged])
    tmp.replace(path)
    return path
