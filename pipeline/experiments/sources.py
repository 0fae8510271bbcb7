"""Source datasets: record a learner's run on a source task, and index a dataset for TIMBREL.

`recording` is the one recording loop, shared by `timbrel record` and
the trial runner, which records each transfer condition's source once per
seed (`source_for`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.core import Agent, EpisodeResult, InstanceSource, RunHook, run_trial
from pipeline.store import FORMATS, DatasetWriter, Recorder, RunInfo
from pipeline.store.writer import Mode
from pipeline.transfer import IndexConfig, index_dataset

if TYPE_CHECKING:
    from pipeline.experiments.trials import TrialJob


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
    run = RunInfo(tasks.get_spec(task), name, agent.params(), seed)
    with DatasetWriter(out, run, formats=formats, mode=mode) as writer:
        all_hooks = [Recorder(writer), *hooks]
        yield run_trial(tasks.make(task), agent, episodes, seed, all_hooks, writer.first_episode)


def source_for(job: TrialJob) -> InstanceSource | None:
    """The condition's instance source: its dataset (recorded once per seed if a recipe) and mapping."""
    cond = job.condition
    if not cond.transfers:
        return None
    dataset = cond.source_dataset
    if dataset is None:
        recipe = cond.source
        assert recipe is not None
        dataset = job.sources / recipe.slug / f"seed-{job.seed}"
        if not (dataset / ".complete").exists():
            tmp = dataset.with_name(f".{dataset.name}.{os.getpid()}.tmp")
            tmp.mkdir(parents=True, exist_ok=True)
            learner = make_agent(recipe.agent, tasks.get_spec(recipe.task), job.seed, recipe.options or None)
            with recording(
                tmp, recipe.task, recipe.agent, learner, recipe.episodes, job.seed, mode="overwrite"
            ) as trial:
                for _ in trial:
                    pass
            (tmp / ".complete").write_text(json.dumps(asdict(recipe), default=str))
            os.replace(tmp, dataset)
    return index_dataset(dataset, tasks.get_spec(cond.task), cond.mapping, IndexConfig(**cond.index))
