"""`--rerun FILE.rrd`: the optional runner hook that logs a run to a rerun recording.

Used by `timbrel learn` and `timbrel record`. `replay` (and rerun) are
imported only inside `rerun_hooks`, when a file was asked for, so a run
without `--rerun` never loads them (`replay` sits on top of `pipeline`).
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import Any

from pipeline.core.loop import RunHook
from pipeline.tasks.spec import TaskSpec


def check_rerun_path(path: Path | None) -> Path | None:
    """`path` as a Path (None stays None), or a one-line error before anything runs."""
    if path is None:
        return None
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"--rerun {path}: the recording's file name must end in .rrd, e.g. run.rrd")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"--rerun {path}: folder {path.parent} does not exist; create it first")
    return path


def rerun_hooks(
    stack: ExitStack, path: Path | None, task: TaskSpec, agent: Any, name: str, seed: int
) -> list[RunHook]:
    """[] without a path; else a `replay.RerunLogger` writing `path`, closed when `stack` closes.

    `name` and `seed` describe the run in the recording's `run/info` panel.
    """
    if path is None:
        return []
    from replay import LoggerConfig, open_logger

    params = ", ".join(f"`{k}` {v}" for k, v in agent.params().items())
    config = LoggerConfig(description=f"**{name}**, seed {seed}\n\n{params}")
    return [stack.enter_context(open_logger(path, task, config, agent=agent))]
