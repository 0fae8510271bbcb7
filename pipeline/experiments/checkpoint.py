"""Checkpoints: a run between two episodes (agent, task, table so far), pickled to continue it exactly.

The runner (`runner.py`) writes one beside the table it continues, `NAME.ckpt.pkl` next to
`NAME.parquet`, at most every `checkpoint_seconds`, to a temporary file then renamed, so a kill
leaves the previous one whole; it deletes it when the run finishes. A checkpoint is used only by a
run of the same fingerprint and seed, of this checkpoint `FORMAT`, and of the same learners' code
(`agents_code()`: the agents' tables change layout between versions, and an agent unpickled into
code that reads another layout would go on from garbage, or crash inside a compiled kernel); any
other one is ignored, with a line on stderr, and its run starts over. Checkpoints written before
the one runner (format 1: `checkpoint.pkl` of `timbrel learn`, `trial-k.ckpt.pkl` before it) are
not read. Checkpoints are pickles: load folders you trust only.
"""

from __future__ import annotations

import functools
import gzip
import os
import pickle
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

import pipeline.agents
from pipeline.agents.kernel_cache import sources_digest
from pipeline.core.agent import Agent
from pipeline.experiments.table import Columns

FORMAT = 2
"""The checkpoint format this code writes and reads (1: before the one runner)."""


@functools.cache
def agents_code() -> str:
    """The digest of the learners' source files, which a checkpoint's agent was built by."""
    return sources_digest(Path(pipeline.agents.__file__).parent)


@dataclass
class Checkpoint:
    """A run between two episodes: enough to continue it exactly."""

    fingerprint: dict[str, Any]
    """What the run is (its condition or config); a checkpoint of anything else is not used."""
    seed: int
    agent: Agent
    env: gym.Env
    columns: Columns
    """The per-episode table so far (`table.py`)."""
    wall_seconds: float
    """Wall time the run spent before this checkpoint."""
    code: str = field(default_factory=agents_code)
    """`agents_code()` of the process that made it."""
    format: int = FORMAT
    """The checkpoint format that wrote it."""


def _ignored(path: Path, why: str) -> None:
    print(f"timbrel: ignoring checkpoint {path} ({why}); starting that run over", file=sys.stderr)


def load_checkpoint(path: Path, fingerprint: dict[str, Any], seed: int) -> Checkpoint | None:
    """The checkpoint at `path` if there is a usable one for this fingerprint and seed, else None."""
    if not path.exists():
        return None
    try:
        with path.open("rb") as f:
            ckpt = pickle.load(f)
    except Exception as exc:  # a checkpoint cut short by a kill, or from another version: start over
        _ignored(path, f"{exc!r}")
        return None
    if not isinstance(ckpt, Checkpoint):
        _ignored(path, "not a timbrel checkpoint")
        return None
    written = vars(ckpt).get("format", 1)  # not getattr: the class default would answer for older ones
    if written != FORMAT:
        _ignored(path, f"checkpoint format {written}, written by another timbrel; this one reads {FORMAT}")
        return None
    if ckpt.fingerprint != fingerprint or ckpt.seed != seed:
        return None
    if ckpt.code != agents_code():
        _ignored(path, "written by other learner code")
        return None
    return ckpt


def save_checkpoint(path: Path, ckpt: Checkpoint) -> Exception | None:
    """Pickle `ckpt` to `path` atomically; returns why, if its agent cannot be pickled (nothing written)."""
    return pickle_atomically(path, ckpt)


def pickle_atomically(path: Path, thing: object, compress: bool = False) -> Exception | None:
    """Pickle `thing` to `path` through a temporary file then renamed, so a kill leaves the previous file
    whole (`compress`: gzip, at its fastest level); returns why, if it cannot be pickled (nothing written)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with gzip.open(tmp, "wb", compresslevel=1) if compress else tmp.open("wb") as f:
            pickle.dump(thing, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        tmp.unlink(missing_ok=True)
        return exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return None
