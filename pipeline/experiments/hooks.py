"""Where the transfer stage plugs into the trial runner.

A condition with a source needs two things the runner does not own: a way to
record a source dataset (the store, branch `store`) and a way to turn a
dataset plus a mapping into an `InstanceSource` for Fitted R-MAX (the
transfer stage, branch `transfer`). Each registers its function here, from a
module listed in `_MODULES` (imported on demand, in every worker process);
until then a condition with a source fails with a clear error.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.agents.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec

SourceRecorder = Callable[[str, str, dict[str, Any], int, int, Path], None]
"""(task id, agent, agent options, episodes, seed, folder): record a source dataset into `folder`."""
SourceBuilder = Callable[[TaskSpec, Path, Path | None, dict[str, Any]], InstanceSource]
"""(target task, dataset folder, mapping file or None for the default, `IndexConfig` fields):
TIMBREL's instance source."""

HOOKS: dict[str, Callable[..., Any]] = {}
"""`record` -> SourceRecorder, `build` -> SourceBuilder, once the modules providing them are merged."""

_MODULES: tuple[str, ...] = ("pipeline.experiments.sources",)
"""Modules that register hooks here (the store's recorder, the transfer stage)."""


class TransferUnavailable(ValueError):
    """A condition needs the store or the transfer stage, and it is not installed yet."""


def register_hook(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: `@register_hook("record")` or `@register_hook("build")`."""

    def add(fn: Callable[..., Any]) -> Callable[..., Any]:
        HOOKS[name] = fn
        return fn

    return add


def hook(name: str, needed_by: str) -> Callable[..., Any]:
    """The hook `name`, or `TransferUnavailable` saying what `needed_by` is waiting for."""
    for module in _MODULES:
        importlib.import_module(module)
    try:
        return HOOKS[name]
    except KeyError:
        what = {
            "record": "recording source datasets (pipeline.store)",
            "build": "TIMBREL (pipeline.transfer)",
        }
        raise TransferUnavailable(
            f"{needed_by} needs {what.get(name, name)}, which is not available in this install yet: "
            f"no {name!r} hook is registered in pipeline.experiments.hooks; run the conditions without "
            f"a source, or update timbrel"
        ) from None
