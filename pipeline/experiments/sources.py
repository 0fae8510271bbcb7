"""Source datasets: record a learner's run on a source task.

`recording` is the one recording loop, shared by `timbrel record` and
the trial runner, which records each transfer condition's source once per
seed and indexes it for TIMBREL (`trials.source_for`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from pipeline import tasks
from pipeline.core import Agent, EpisodeResult, RunHook, run_trial
from pipeline.store import FORMATS, DatasetWriter, Recorder, RunInfo
from pipeline.store.writer import Mode


@contextmanager
def recording(
    out: Path,
    task: str,
    name: str,
    agent: Agent,
    episodes: int,
    seed: int,
    *,
    mode: Mode = "new",
    formats: tuple[str, ...] = FORMATS,
    hooks: Sequence[RunHook] = (),
) -> Iterator[Iterator[EpisodeResult]]:
    """Open (and lock) the dataset `out`, then give the trial of `agent` (registered as `name`) on `task`
    as an iterator of finished episodes, each written to the dataset; the dataset is final on exit."""
    spec = tasks.resolve(task)
    run = RunInfo(spec, name, agent.params(), seed)
    with DatasetWriter(out, run, formats=formats, mode=mode) as writer:
        all_hooks = [Recorder(writer), *hooks]
        yield run_trial(tasks.make(spec), agent, episodes, seed, all_hooks, writer.first_episode)
