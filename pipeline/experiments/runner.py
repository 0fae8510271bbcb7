"""The one trial runner: `timbrel learn`, `timbrel experiment` and `timbrel reproduce` all run through it.

A run is one seed of one recipe (a `learn` config, or an experiment's
condition), named by its fingerprint: the recipe as JSON-safe data, without
what does not change what the run computes. The runner

- continues from the run's checkpoint if it has a usable one (`checkpoint.py`:
  same fingerprint, seed, format and learners' code), else builds the agent
  and the task afresh; the episodes after the checkpoint run again, so a
  resumed run writes the table an uninterrupted one writes (seconds aside);
- adds every finished episode to the per-episode table (`table.py`: NaN for
  a statistic an episode does not report), rewrites it at most every
  `flush_seconds` (0: after every episode) and checkpoints at most every
  `checkpoint_seconds` (0: never; an agent that cannot be pickled is not
  checkpointed again, and a kill restarts its run);
- says in one message, `another_run`, what differs when a folder holds
  another run.

    ckpt = start(plan, fresh)           # its checkpoint, or fresh() -> (agent, task)
    outcome = run(plan, ckpt, hooks)    # the episodes still to run; the table on disk
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from pipeline.core.agent import Agent
from pipeline.core.loop import EpisodeResult, RunHook, run_episode
from pipeline.experiments.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from pipeline.experiments.table import Columns, append, empty_columns, write_table

Fresh = Callable[[], tuple[Agent, gym.Env]]
"""Builds a run's agent and task afresh (the task seeded by the run's first episode)."""


def fingerprint(recipe: Mapping[str, Any], leave_out: Iterable[str] = ()) -> dict[str, Any]:
    """A recipe as JSON-safe data (paths and the like as strings), without the fields `leave_out` names."""
    skip = set(leave_out)
    data = json.loads(json.dumps(dict(recipe), default=str))
    return {k: v for k, v in data.items() if k not in skip}


def differences(theirs: Mapping[str, Any], ours: Mapping[str, Any]) -> list[str]:
    """What differs between two fingerprints (seed first): `seed 0, not 3`, one entry per field."""
    keys = sorted(ours.keys() | theirs.keys(), key=lambda k: (k != "seed", k))
    return [f"{k} {theirs.get(k)!r}, not {ours.get(k)!r}" for k in keys if theirs.get(k) != ours.get(k)]


def another_run(where: Path, theirs: Mapping[str, Any], ours: Mapping[str, Any], remedy: str) -> ValueError:
    """The one error for a folder that holds another run: what differs, then what to do."""
    differ = "; ".join(differences(theirs, ours)) or "its table is missing"
    return ValueError(f"{where} holds another run ({differ}): {remedy}")


@dataclass(frozen=True)
class RunPlan:
    """One run to do: what it is, how long, and where its table and checkpoint go."""

    fingerprint: dict[str, Any]
    """What the run is (JSON-safe); a checkpoint of another fingerprint is not used."""
    seed: int
    """Seed of the task's start perturbation (reset once, at the first episode) and of the agent."""
    episodes: int
    """Episodes the run has when it is done."""
    table: Path
    """The per-episode table, rewritten as episodes finish."""
    checkpoint: Path
    """The checkpoint: `NAME.ckpt.pkl` beside `NAME.parquet`."""
    flush_seconds: float = 0.0
    """Rewrite the table at most this often (0: after every episode)."""
    checkpoint_seconds: float = 120.0
    """Checkpoint at most this often (0: never)."""


@dataclass(frozen=True)
class RunOutcome:
    """A finished run."""

    columns: Columns
    """Its per-episode table, by column."""
    wall_seconds: float
    """Wall time of the whole run, across its starts (what ran before a checkpoint included)."""
    agent: Agent
    """The agent at the end of the run."""


def start(plan: RunPlan, fresh: Fresh, resume: bool = True) -> Checkpoint:
    """The run's checkpoint if it has a usable one (and `resume`), else a fresh agent and task.

    Nothing is written. The `wall_seconds` count this call (building the agent and its source is part
    of the run).
    """
    began = time.perf_counter()
    ckpt = load_checkpoint(plan.checkpoint, plan.fingerprint, plan.seed) if resume else None
    if ckpt is None:
        if resume and plan.table.exists():
            print(f"timbrel: {plan.table}: no usable checkpoint to continue from: starting that run over",
                  file=sys.stderr)  # fmt: skip
        agent, env = fresh()
        ckpt = Checkpoint(plan.fingerprint, plan.seed, agent, env, empty_columns(), 0.0)
    ckpt.wall_seconds += time.perf_counter() - began
    return ckpt


class _TableHook:
    """A run hook: adds each finished episode to the table, rewrites it and checkpoints when they are due."""

    def __init__(self, plan: RunPlan, ckpt: Checkpoint, report: Callable[[int], None]) -> None:
        self.plan, self.ckpt, self.report = plan, ckpt, report
        self.started = time.perf_counter()
        self._flushed_at = self._saved_at = time.monotonic()
        self._unflushed = 0
        self._checkpoints = plan.checkpoint_seconds > 0

    def on_transition(self, episode: int, step: int, transition: object) -> None:
        pass

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        append(self.ckpt.columns, result)
        self._unflushed += 1
        now = time.monotonic()
        if self._checkpoints and now - self._saved_at >= self.plan.checkpoint_seconds:
            self._checkpoint()
            self._saved_at = time.monotonic()
        if now - self._flushed_at >= self.plan.flush_seconds:
            self.flush()  # after the checkpoint: a report that stops the run finds both up to date

    def flush(self) -> None:
        """Rewrite the table and report the episodes added since the last flush."""
        write_table(self.ckpt.columns, self.plan.table)
        self.report(self._unflushed)
        self._unflushed = 0
        self._flushed_at = time.monotonic()

    def flush_rest(self) -> None:
        """At the end of the run: write what the table has not yet (and a table for a run with none)."""
        if self._unflushed or not self.plan.table.exists():
            self.flush()

    def wall_seconds(self) -> float:
        return self.ckpt.wall_seconds + time.perf_counter() - self.started

    def _checkpoint(self) -> None:
        ran_before = self.ckpt.wall_seconds
        self.ckpt.wall_seconds = self.wall_seconds()  # as the checkpoint is: what a resumed run adds to
        try:
            failed = save_checkpoint(self.plan.checkpoint, self.ckpt)
        finally:
            self.ckpt.wall_seconds = ran_before
        if failed is not None:
            self._checkpoints = False
            print(
                f"timbrel: {self.plan.table}: agent cannot be checkpointed ({failed!r}); a kill restarts "
                "its run",
                file=sys.stderr,
            )


def run(
    plan: RunPlan,
    ckpt: Checkpoint,
    hooks: Sequence[RunHook] = (),
    report: Callable[[int], None] = lambda n: None,
) -> RunOutcome:
    """Run the episodes `ckpt` has not; `report(n)` hears of every n episodes written to the table.

    The table's hook runs first, so every other hook sees an episode only once the table holds it.
    The checkpoint is left for the caller to delete once it has written what marks the run finished.
    """
    table = _TableHook(plan, ckpt, report)
    done = len(ckpt.columns["episode"])
    if done:
        report(done)
    for episode in range(done, plan.episodes):
        seed = plan.seed if episode == 0 else None  # one seed per run: the task is reset with it once
        run_episode(ckpt.env, ckpt.agent, episode, [table, *hooks], seed=seed)
    table.flush_rest()
    return RunOutcome(ckpt.columns, table.wall_seconds(), ckpt.agent)
