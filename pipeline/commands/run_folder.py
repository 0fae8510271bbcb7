"""The folder of one `timbrel learn` run: never mixed with another, its table written as it goes.

- `episodes.parquet` is rewritten (atomically) after every episode, so Ctrl-C,
  SIGTERM or kill -9 keeps every finished episode;
- `checkpoint.pkl` holds the agent, the task and the table between two
  episodes, pickled at most every `checkpoint_seconds` (the experiment
  runner's `Checkpoint`); `--resume` continues from it, exactly, and it is
  deleted when the run finishes;
- a folder that holds a dataset is refused, one that holds another run too,
  unless `--overwrite` (replace it) or `--resume` (continue it).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import files
from pipeline.core.agent import Agent
from pipeline.core.loop import EpisodeResult
from pipeline.experiments.trials import write_parquet

TABLE = "episodes.parquet"
CHECKPOINT = "checkpoint.pkl"
RUN_FILES = (TABLE, CHECKPOINT)
"""Files whose presence means the folder holds a run (one that never finished an episode loses nothing)."""
OURS = (*RUN_FILES, "config.json", "task.json", "curve.png", "minari-source")
"""What a run folder may hold before its first episode (`--source minari:NAME` imports into minari-source
first; a run killed before its first episode leaves config.json): a folder of other files holds no run."""
NOT_THE_RUN = ("out", "progress", "overwrite", "resume", "checkpoint_seconds", "episodes", "rerun", "record")
"""`LearnConfig` fields that do not change what the run computes (episodes: a run can be extended)."""
STATS = ("known_fraction", "backups", "planning_calls", "jumps", "source_rows", "source_instances")
"""Agent statistics stored per episode (0 where the agent does not report them)."""
GUARD_STATS = ("guard_dropped", "guard_dropped_share", "guard_source_off", "guard_ties")
"""What the transfer guard did (`fitted_rmax.guard.GuardLog`): columns only of runs that report them."""
TYPES = {"episode": pa.int32(), "steps": pa.int32(), "return": pa.float64(), "goal": pa.bool_()}


def check_out(out: Path, overwrite: bool, resume: bool) -> None:
    """Refuse an output folder that is a file, holds a dataset, or holds a run we may not touch."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: a file, not a folder: choose another --out")
    if (out / "manifest.json").exists():
        raise ValueError(f"{out} holds a dataset (manifest.json): write the run to another --out")
    held = [name for name in RUN_FILES if (out / name).exists()]
    others = sorted(p.name for p in out.iterdir() if p.name not in OURS) if out.is_dir() else []
    if others and not any((out / name).exists() for name in OURS):
        raise ValueError(
            f"{out}: a folder that holds no run but other files ({others[0]}, ...); write the run to a new "
            "or empty folder (--out)"
        )
    if held and not (overwrite or resume):
        raise ValueError(
            f"{out} already holds a run ({held[0]}): continue it with --resume, replace it with "
            "--overwrite, or choose another --out"
        )
    if overwrite:
        for name in (TABLE, CHECKPOINT):
            (out / name).unlink(missing_ok=True)


def fingerprint(learn: Mapping[str, Any]) -> dict[str, Any]:
    """What must match for `--resume` to continue a run: the config but for where and how long."""
    data = json.loads(json.dumps(dict(learn), default=str))
    return {k: v for k, v in data.items() if k not in NOT_THE_RUN}


def check_same_run(out: Path, learn: Mapping[str, Any]) -> None:
    """For `--resume`: the run in `out` must be of this config (its config.json), else a `ValueError`."""
    path = out / "config.json"
    if not path.exists():
        return
    try:
        theirs = fingerprint(files.loads_json(path.read_text(), "JSON")["learn"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(
            f"{path}: not a timbrel learn config ({exc}); use --overwrite to replace it"
        ) from None
    ours = fingerprint(learn)
    differ = [
        f"{k} {theirs.get(k)!r}, not {ours.get(k)!r}" for k in ours | theirs if theirs.get(k) != ours.get(k)
    ]
    if differ:
        raise ValueError(
            f"{out} holds a different run ({'; '.join(differ)}): --resume continues the same run only; "
            "use --overwrite or another --out"
        )


def empty_columns() -> dict[str, list[Any]]:
    return {name: [] for name in (*TYPES, "seconds", *STATS)}


def append(columns: dict[str, list[Any]], result: EpisodeResult) -> None:
    """Add one episode's row."""
    values = {"episode": result.episode, "steps": result.steps, "return": result.ret, "goal": result.goal}
    for name, value in values.items():
        columns[name].append(value)
    columns["seconds"].append(result.seconds)
    for name in STATS:
        columns[name].append(float(result.stats.get(name, 0.0)))
    for name in GUARD_STATS:
        if name in result.stats and name not in columns:
            columns[name] = [0.0] * (len(columns["episode"]) - 1)
        if name in columns:
            columns[name].append(float(result.stats.get(name, 0.0)))


def results(columns: Mapping[str, list[Any]]) -> list[EpisodeResult]:
    """The episode results a table holds (its agent statistics as `stats`)."""
    n = len(columns["episode"])
    return [
        EpisodeResult(
            int(columns["episode"][i]), int(columns["steps"][i]), float(columns["return"][i]),
            bool(columns["goal"][i]), float(columns["seconds"][i]),
            {name: float(columns[name][i]) for name in (*STATS, *GUARD_STATS) if name in columns},
        )
        for i in range(n)
    ]  # fmt: skip


def write_table(columns: Mapping[str, list[Any]], path: Path) -> None:
    """The per-episode Parquet table, written to a temporary file and renamed (a kill leaves a whole one)."""
    table = pa.table(
        {name: pa.array(values, TYPES.get(name, pa.float64())) for name, values in columns.items()}
    )
    write_parquet(table, path)


def read_table(path: Path) -> dict[str, list[Any]]:
    """A table `write_table` wrote, by column (the columns of `empty_columns`)."""
    table = pq.read_table(path)
    missing = sorted(set(empty_columns()) - set(table.column_names))
    if missing:
        raise ValueError(f"{path}: not a timbrel learn table (no column {', '.join(missing)})")
    names = [*empty_columns(), *(n for n in GUARD_STATS if n in table.column_names)]
    return {name: table.column(name).to_pylist() for name in names}


class TableHook:
    """A run hook: adds each finished episode to the table, rewrites it, and checkpoints when due."""

    def __init__(
        self, path: Path, columns: dict[str, list[Any]], every: float, checkpoint: Callable[[], None]
    ) -> None:
        self.path, self.columns, self.every, self.checkpoint = path, columns, every, checkpoint
        self._saved_at = time.monotonic()

    def on_transition(self, episode: int, step: int, transition: object) -> None:
        pass

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        append(self.columns, result)
        write_table(self.columns, self.path)
        if self.every > 0 and time.monotonic() - self._saved_at >= self.every:
            self.checkpoint()
            self._saved_at = time.monotonic()
