"""The store and the transfer stage, plugged into the trial runner's hooks.

`record`: a source dataset, recorded with `pipeline.store.record`.
`build`: TIMBREL's instance source for a target task from a dataset and a
mapping (the built-in one for the two tasks when none is given).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.agents.instances import InstanceSource
from pipeline.experiments.hooks import register_hook
from pipeline.tasks.spec import TaskSpec


@register_hook("record")
def record_source(
    task: str, agent: str, options: dict[str, Any], episodes: int, seed: int, folder: Path
) -> None:
    """Record `episodes` episodes of `agent` on `task` with `seed` into the dataset folder `folder`."""
    from pipeline.store.record import RecordConfig, record

    record(
        RecordConfig(
            out=folder,
            task=task,
            agent=agent,
            episodes=episodes,
            seed=seed,
            mode="overwrite",
            progress=False,
            options=dict(options or {}),
        )
    )


@register_hook("build")
def build_source(
    target: TaskSpec, dataset: Path, mapping: Path | None, index: dict[str, Any] | None = None
) -> InstanceSource:
    """The lazy source index of `dataset` for `target`, with `IndexConfig` fields `index`."""
    from pipeline.transfer import IndexConfig, index_dataset

    return index_dataset(dataset, target, mapping, IndexConfig(**(index or {})))
