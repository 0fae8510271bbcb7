"""Settings that shape a trial's results beyond its condition's own fields, for its fingerprint.

Defaults are written out (so a later change of default never passes an
older trial off as one run with the new default).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def index_settings(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The source index settings that shape a trial's results: `IndexConfig`'s defaults, then `overrides`."""
    from pipeline.transfer import IndexConfig

    config = IndexConfig(**overrides)
    return {"merge": config.merge, "terminal": config.terminal}


def transfer_guard(agent: str, options: Mapping[str, Any]) -> str | None:
    """Fitted R-MAX's transfer guard under `options`, its default included; None for any other agent."""
    if agent != "fitted-rmax":
        return None
    from pipeline.agents.fitted_rmax.config import FittedRMaxConfig

    return str(options.get("transfer_guard", FittedRMaxConfig().transfer_guard))


AUTO = "auto"
"""The mapping that stands for "search it from the run's first episodes" (`--mapping auto`): the string, never
a `Path` (a mapping file called `auto` is a path)."""
DEFAULT_MAPPING_EPISODES = 1
"""Episodes learnt alone before the search of `--mapping auto`, unless asked otherwise."""
SEARCH_FILES = ("mapping-search.json", "mapping.toml")
"""What a run with `--mapping auto` writes beside its table once it has searched: the ranked table and the
chosen mapping (`auto_mapping.MappingFiles`; `trial-k.` before each in an experiment's condition folder)."""


def is_auto(mapping: object) -> bool:
    """Whether a mapping setting (a path, a string or None) asks for the mapping search."""
    return isinstance(mapping, str) and mapping == AUTO
