"""timbrel: Transferring Instances for Model-Based REinforcement Learning.

`pipeline.tasks` (imported on first use, e.g. `pipeline.tasks.make("mc3d")`)
registers the Mountain Car tasks with Gymnasium; importing the bare package
loads nothing else, so that `timbrel --help` starts fast.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from types import ModuleType

try:
    __version__ = version("timbrel")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "tasks"]


def __getattr__(name: str) -> ModuleType:
    if name == "tasks":
        return import_module("pipeline.tasks")
    raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
