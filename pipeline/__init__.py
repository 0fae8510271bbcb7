"""timbrel: Transferring Instances for Model-Based REinforcement Learning.

Importing the package registers the Mountain Car tasks with Gymnasium.
"""

from importlib.metadata import PackageNotFoundError, version

from pipeline import tasks

try:
    __version__ = version("timbrel")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "tasks"]
