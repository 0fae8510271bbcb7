"""`timbrel bench cli`: how long `timbrel --version` and `timbrel --help` take to start, as a user runs them.

Each command runs as a fresh subprocess of this interpreter, exactly as the
`timbrel` console script calls `pipeline.cli.main`, in turns with the
baseline `python -c pass` (the interpreter's own start-up, measured in the
same run), so that a slow stretch of a shared machine hits both. Wall time,
since start-up is what a user waits for; the row's figure is the median of
the repeats.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

from pipeline.bench.table import BenchConfig, BenchRow, Spread, register_bench

CONSOLE_SCRIPT = "import sys; from pipeline.cli import main; sys.argv[0] = 'timbrel'; sys.exit(main())"
"""What the `timbrel` console script runs."""


def _seconds(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ)
    return time.perf_counter() - start


def startup_rows(repeats: int) -> list[BenchRow]:
    """One row per command: its start-up against `python -c pass`, `repeats` runs each, in turns."""
    baseline = [sys.executable, "-c", "pass"]
    commands = {flag: [sys.executable, "-c", CONSOLE_SCRIPT, flag] for flag in ("--version", "--help")}
    _seconds(commands["--version"])  # a first run fills the OS file cache and Python's bytecode cache
    times: dict[str, list[float]] = {"base": [], **{flag: [] for flag in commands}}
    for _ in range(repeats):
        times["base"].append(_seconds(baseline))
        for flag, argv in commands.items():
            times[flag].append(_seconds(argv))
    base = Spread.of(times["base"], 1000.0)
    rows = []
    for flag in commands:
        ours = Spread.of(times[flag], 1000.0)
        note = f"goal <= 300 ms; {repeats} runs each, in turns"
        rows.append(
            BenchRow("cli", f"start-up, timbrel {flag}", ours.median, base.median, "ms (wall)",
                     "python -c pass", False, note, ours, base)
        )  # fmt: skip
    return rows


@register_bench("cli")
def bench_cli(cfg: BenchConfig) -> list[BenchRow]:
    return startup_rows(2 if cfg.quick else 10)
