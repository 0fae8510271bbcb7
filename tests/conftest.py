"""Shared test helpers: `timbrel(...)` runs the command line as a user would."""

from __future__ import annotations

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
