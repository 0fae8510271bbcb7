"""A committed trial run again from its done marker, and its table compared with the one on disk.

A done marker (`trial-k.json`) holds the trial's condition fingerprint and
seed: enough to rebuild the condition and run the trial again, in a
temporary folder, with its source recorded afresh. Every column of the two
tables must match exactly but `seconds`, the only timing column; the first
difference is named.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pipeline.core import files
from pipeline.experiments.settings import is_auto
from pipeline.experiments.table import read_table
from pipeline.experiments.trials import Condition, SourceRecipe, TrialJob, run_trial_job

TIMING_COLUMNS = frozenset({"seconds"})
"""Columns that measure time, not behaviour: never compared."""


def _mapping(recorded: str | None) -> Path | str | None:
    """A fingerprint's mapping: a file, the search (`auto`), or the built-in one (None)."""
    return None if not recorded else recorded if is_auto(recorded) else Path(recorded)


def condition_from_fingerprint(fingerprint: dict[str, Any]) -> Condition:
    """The condition a done marker's fingerprint describes (its fingerprint must be that very one)."""
    fp = fingerprint
    options = dict(fp.get("options", {}))
    source = SourceRecipe(**fp["source"]) if fp.get("source") else None
    transfers = source is not None or fp.get("source_dataset") is not None
    if transfers:  # a fingerprint leaves out the paper's "none" (and trials from before the guard ran none)
        options["transfer_guard"] = fp.get("guard", "none")
    condition = Condition(
        label=fp["label"], task=fp["task"], agent=fp["agent"], episodes=int(fp["episodes"]),
        options=options, source=source,
        source_dataset=Path(fp["source_dataset"]) if fp.get("source_dataset") else None,
        mapping=_mapping(fp.get("mapping")), mapping_episodes=fp.get("mapping_episodes"),
        index=dict(fp.get("index", {})) if transfers else {},
        more_sources=tuple(SourceRecipe(**r) for r in fp.get("more_sources", ())),
    )  # fmt: skip
    if condition.fingerprint() != fp:
        rebuilt = condition.fingerprint()
        keys = sorted(k for k in rebuilt.keys() | fp.keys() if rebuilt.get(k) != fp.get(k))
        raise ValueError(f"this code cannot rebuild the trial's condition: {', '.join(keys)} differ")
    return condition


@dataclass(frozen=True)
class Comparison:
    """A rerun trial's table against the committed one."""

    episodes: int
    """Episodes compared."""
    columns: tuple[str, ...]
    """Columns compared."""
    difference: str | None
    """The first difference ("column steps, episode 12: 388 here, 401 committed"), None if identical."""


def compare(ours: dict[str, list[Any]], committed: dict[str, list[Any]], episodes: int) -> Comparison:
    """Compare the first `episodes` rows of every column both tables have but the timing ones."""
    names = [c for c in committed if c not in TIMING_COLUMNS]
    missing = [c for c in names if c not in ours]
    if missing:
        return Comparison(episodes, tuple(names), f"column {missing[0]} is not written by this code")
    for name in names:
        for i, (x, y) in enumerate(zip(ours[name][:episodes], committed[name][:episodes], strict=True)):
            if not (x == y or (_is_nan(x) and _is_nan(y))):
                where = f"column {name}, episode {i + 1}: {x} here, {y} committed"
                return Comparison(episodes, tuple(names), where)
    return Comparison(episodes, tuple(names), None)


def _is_nan(x: object) -> bool:
    return isinstance(x, float) and x != x


def reproduce(marker_path: Path, episodes: int | None = None) -> Comparison:
    """Run the trial of a done marker again (its first `episodes` episodes; None: all) and compare."""
    try:
        marker = files.loads_json(marker_path.read_text(), "JSON")
        fingerprint, seed, trial = marker["condition"], int(marker["seed"]), int(marker["trial"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{marker_path}: not a trial done marker ({exc})") from None
    table_path = marker_path.with_suffix(".parquet")
    if not table_path.exists():
        raise ValueError(f"{table_path}: missing; the marker has no table to compare with")
    committed = read_table(table_path)
    condition = condition_from_fingerprint(fingerprint)
    n = len(committed["episode"]) if episodes is None else min(episodes, len(committed["episode"]))
    short = replace(condition, episodes=n)
    with tempfile.TemporaryDirectory(prefix="timbrel-reproduce-") as tmp:
        job = TrialJob(
            short, trial, seed, Path(tmp) / short.slug, Path(tmp) / "sources", checkpoint_seconds=0
        )
        outcome = run_trial_job(job)
    return compare(outcome.columns, committed, n)
