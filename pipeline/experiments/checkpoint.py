"""Checkpoints: a run between two episodes (agent, task, table so far), pickled to continue it exactly.

Used by the experiment runner (`trials.py`, one per trial) and by `timbrel learn --resume`. A
checkpoint is written to a temporary file and renamed, so a kill leaves the previous one whole.
Checkpoints are pickles: load folders you trust only. A checkpoint records the digest of the
learners' code (`pipeline/agents/*.py`) and is not used by other code: the agents' tables change
layout between versions, and an agent unpickled into code that reads another layout would go on
from garbage (or crash inside a compiled kernel).
"""

from __future__ import annotations

import functools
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
    columns: dict[str, list[Any]]
    """The per-episode table so far, by column."""
    wall_seconds: float
    code: str = field(default_factory=agents_code)
    """`agents_code()` of the process that made it."""


def load_checkpoint(path: Path, fingerprint: dict[str, Any], seed: int) -> Checkpoint | None:
    """The checkpoint at `path` if there is a usable one for this fingerprint and seed, else None."""
    if not path.exists():
        return None
    try:
        with path.open("rb") as f:
            ckpt = pickle.load(f)
    except Exception as exc:  # a checkpoint cut short by a kill, or from another version: start over
        print(f"timbrel: ignoring checkpoint {path} ({exc!r}); starting that run over", file=sys.stderr)
        return None
    if not isinstance(ckpt, Checkpoint) or ckpt.fingerprint != fingerprint or ckpt.seed != seed:
        return None
    if getattr(ckpt, "code", None) != agents_code():  # checkpoints from before the field have none
        print(f"timbrel: ignoring checkpoint {path} (written by other learner code); starting that run over",
              file=sys.stderr)  # fmt: skip
        return None
    return ckpt


def save_checkpoint(path: Path, ckpt: Checkpoint) -> Exception | None:
    """Pickle `ckpt` to `path` atomically; returns why, if its agent cannot be pickled (nothing written)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("wb") as f:
            pickle.dump(ckpt, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        tmp.unlink(missing_ok=True)
        return exc
    return None
