"""TIMBREL's mapping stage: inter-task mappings and the lazy source index.

Nothing here knows a particular task: mappings name variables and actions,
`TaskSpec`s say what they are.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.core.source_set import SourceSet
from pipeline.tasks.spec import TaskSpec
from pipeline.transfer.index import (
    DEFAULT_K,
    IndexConfig,
    IndexStats,
    NoSourceDataWarning,
    SourceIndex,
)
from pipeline.transfer.mapping import (
    InterTaskMapping,
    StateAlternative,
    builtin_pairs,
    find_mapping,
    load_mapping,
)
from pipeline.transfer.source import SourceInstances, from_dataset

__all__ = [
    "DEFAULT_K",
    "IndexConfig",
    "IndexStats",
    "InterTaskMapping",
    "NoSourceDataWarning",
    "SourceIndex",
    "SourceInstances",
    "SourceSet",
    "StateAlternative",
    "builtin_pairs",
    "find_mapping",
    "from_dataset",
    "index_dataset",
    "load_mapping",
]


def index_dataset(
    path: Path | str, target: TaskSpec, mapping: Path | str | None = None, config: IndexConfig | None = None
) -> SourceIndex:
    """The source index of a recorded dataset for `target`, through `mapping` or the built-in one."""
    instances = from_dataset(path)
    return SourceIndex(find_mapping(instances.task, target, mapping), instances, config)
