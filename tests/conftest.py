"""Shared test helpers: `timbrel(...)` runs the command line as a user would."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

TIMBREL = [sys.executable, "-m", "pipeline.cli"]
"""The command line, for tests that start it with `subprocess.Popen` (to signal or kill it)."""


def timbrel(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run `timbrel ARGS...` as a subprocess (this interpreter, `-m pipeline.cli`); text output captured."""
    return subprocess.run(
        [*TIMBREL, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def start(*args: str | Path) -> subprocess.Popen[str]:
    """`timbrel ARGS...` started, its output captured, with the default SIGINT handling (a shell that
    runs the suite in the background ignores SIGINT, and the child would inherit that)."""
    return subprocess.Popen(
        [*TIMBREL, *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
