"""The agent a finished run leaves: `agent.pkl` in a `timbrel learn` run folder, what `timbrel evaluate` runs.

`save_agent` pickles the agent at the end of the run (atomically, like a
checkpoint: `checkpoint.pickle_atomically`; gzip-compressed: Fitted R-MAX's
tables are mostly room to grow: mc3d at the paper's preset pickles to 58 MB
after 3 episodes (1,500 instances), 14 MB compressed, and to 60 MB, 16 MB
compressed, after 8 (3,967)) with the task it learnt, the
learners' code that built it (`checkpoint.agents_code()`) and the timbrel
version; `load_agent` reads it back, or says in one line why it cannot: not
a saved agent, another format, or other learner code (an agent unpickled
into code that reads another layout of its tables would act on garbage, or
crash inside a compiled kernel). Saved agents are pickles: load folders you
trust only.
"""

from __future__ import annotations

import gzip
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pipeline
from pipeline.core.agent import Agent
from pipeline.experiments.checkpoint import agents_code, pickle_atomically
from pipeline.tasks.spec import TaskSpec

AGENT = "agent.pkl"
"""The saved agent's file name in a run folder."""
FORMAT = 1
"""The saved-agent format this code writes and reads."""


@dataclass
class SavedAgent:
    """A learner as its run left it, with what decides whether this code can run it."""

    agent: Agent
    task: dict[str, Any]
    """The `TaskSpec` it learnt, as `to_dict`."""
    episodes: int
    """Episodes it learnt from."""
    code: str = field(default_factory=agents_code)
    version: str = pipeline.__version__
    format: int = FORMAT


def save_agent(path: Path, agent: Agent, task: TaskSpec, episodes: int) -> Exception | None:
    """Pickle `agent` to `path` atomically; returns why, if it cannot be pickled (nothing written)."""
    return pickle_atomically(path, SavedAgent(agent, task.to_dict(), episodes), compress=True)


def load_agent(path: Path) -> SavedAgent:
    """The saved agent at `path`, or a one-line `ValueError` saying why it cannot be run."""
    try:
        with gzip.open(path, "rb") as f:
            saved = pickle.load(f)
    except FileNotFoundError:
        raise
    except Exception as exc:  # cut short, or pickled by code that is gone
        raise ValueError(
            f"{path}: not a readable saved agent ({exc!r}); run the learn command again"
        ) from None
    if not isinstance(saved, SavedAgent):
        raise ValueError(f"{path}: not a timbrel saved agent ({type(saved).__name__})")
    written = vars(saved).get("format")
    if written != FORMAT:
        raise ValueError(f"{path}: saved-agent format {written}; this timbrel reads format {FORMAT}")
    if saved.code != agents_code():
        raise ValueError(
            f"{path}: saved by other learner code (timbrel {saved.version}): evaluate it with that version, "
            "or run the learn command again with --overwrite"
        )
    return saved
