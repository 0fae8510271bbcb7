"""The per-episode table every run writes (`timbrel learn`'s `episodes.parquet`, a trial's `trial-k.parquet`).

One row per finished episode: `episode`, `steps`, `return`, `success` (by
the task's rule; tables written before the task layer call it `goal`, and
`read_table` reads them so), `seconds` (wall time), then one float column per statistic the agent
reported (`EpisodeResult.stats`), in the order they first appeared. A
statistic an episode did not report is NaN in that episode's row, never 0: a
column appears with the first episode that reports it, NaN above. A
statistic named like one of the five base columns is stored as `agent_NAME`.
The table is held by column (`Columns`) while a run goes, so a checkpoint
pickles it with the agent, and written atomically (a kill leaves the
previous file whole).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core.loop import EpisodeResult

Columns = dict[str, list[Any]]
"""A table by column: name -> one value per episode."""

BASE_TYPES = {
    "episode": pa.int64(),
    "steps": pa.int64(),
    "return": pa.float64(),
    "success": pa.bool_(),
    "seconds": pa.float64(),
}
"""The columns of every table, with their types; statistics are float64."""


def empty_columns() -> Columns:
    """A table with no episode yet."""
    return {name: [] for name in BASE_TYPES}


def stat_column(name: str) -> str:
    """The column of agent statistic `name`."""
    return f"agent_{name}" if name in BASE_TYPES else name


def append(columns: Columns, result: EpisodeResult) -> None:
    """Add one episode's row: its statistics, NaN under every column it did not report."""
    n = len(columns["episode"])
    values = (result.episode, result.steps, result.ret, result.success, result.seconds)
    for name, value in zip(BASE_TYPES, values, strict=True):
        columns[name].append(value)
    for name, value in result.stats.items():
        columns.setdefault(stat_column(name), [math.nan] * n).append(float(value))
    for values_ in columns.values():
        if len(values_) == n:
            values_.append(math.nan)  # a statistic this episode did not report


def results(columns: Mapping[str, list[Any]]) -> list[EpisodeResult]:
    """The episode results a table holds; `stats` are the statistics each episode reported (not NaN)."""
    stats = [name for name in columns if name not in BASE_TYPES]
    return [
        EpisodeResult(
            int(columns["episode"][i]), int(columns["steps"][i]), float(columns["return"][i]),
            bool(columns["success"][i]), float(columns["seconds"][i]),
            {name: float(columns[name][i]) for name in stats if not math.isnan(columns[name][i])},
        )
        for i in range(len(columns["episode"]))
    ]  # fmt: skip


def write_table(
    columns: Mapping[str, list[Any]], path: Path, metadata: Mapping[str, str] | None = None
) -> None:
    """Write the table to `path` atomically, with `metadata` as the schema's key-value metadata."""
    arrays = {name: pa.array(values, BASE_TYPES.get(name, pa.float64())) for name, values in columns.items()}
    table = pa.table(arrays)
    if metadata:
        table = table.replace_schema_metadata({k.encode(): v.encode() for k, v in metadata.items()})
    write_parquet(table, path)


def read_table(path: Path) -> Columns:
    """A table `write_table` wrote, by column; a `ValueError` naming the file if it is not one."""
    table = pq.read_table(path)
    if "goal" in table.column_names and "success" not in table.column_names:  # written before tasks as data
        table = table.rename_columns(["success" if c == "goal" else c for c in table.column_names])
    missing = [name for name in BASE_TYPES if name not in table.column_names]
    if missing:
        raise ValueError(f"{path}: not a timbrel episode table (no column {', '.join(missing)})")
    return {name: table.column(name).to_pylist() for name in table.column_names}


def write_parquet(table: pa.Table, path: Path) -> None:
    """Write a Parquet table atomically: a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def write_json(data: Mapping[str, Any], path: Path) -> None:
    """Write a JSON file atomically (paths and other objects as strings)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)
