"""`timbrel bench replay`: the cost of logging a run to rerun.

The same fixed agent runs the same episodes in this process, without hooks
and with a `replay.RerunLogger` writing a `.rrd` file, interleaved, best of 5;
the rows are the wall time and the CPU time (all threads) of both and their
ratio (goal: logging costs at most 1.2x, i.e. the printed speed is >= 0.83x).

For now the agent is the bang-bang policy, whose steps cost almost nothing, so
this is a worst case for the logger's share; once Fitted R-MAX is merged it
should replace it (the issue's goal is about learning time).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pipeline import tasks
from pipeline.agents.simple import BangBangAgent
from pipeline.experiments.bench import BenchConfig, BenchRow, register_bench
from pipeline.experiments.runner import RunHook, run_trial

TASK = "mc2d-standard"


@dataclass(frozen=True)
class Timing:
    """Wall-clock and CPU seconds of one run (CPU: every thread of the process, rerun's included)."""

    wall: float
    cpu: float


def _run(episodes: int, seed: int, hooks: Sequence[RunHook]) -> None:
    spec = tasks.get_spec(TASK)
    for _ in run_trial(tasks.make(TASK, seed=seed), BangBangAgent(spec), episodes, seed, hooks):
        pass


def _timed(episodes: int, seed: int, folder: Path | None) -> Timing:
    """A run without hooks, or (with a folder) logged to `folder / "bench.rrd"`, file closed included."""
    from replay import open_logger

    wall, cpu = time.perf_counter(), time.process_time()
    if folder is None:
        _run(episodes, seed, [])
    else:
        with open_logger(folder / "bench.rrd", tasks.get_spec(TASK)) as logger:
            _run(episodes, seed, [logger])
    return Timing(time.perf_counter() - wall, time.process_time() - cpu)


@register_bench("replay")
def bench_replay(cfg: BenchConfig) -> list[BenchRow]:
    with tempfile.TemporaryDirectory() as folder:
        return measure(cfg, Path(folder))


def measure(cfg: BenchConfig, folder: Path) -> list[BenchRow]:
    """The benchmark, writing its recording to `folder / "bench.rrd"`."""
    episodes, repeats = (3, 1) if cfg.quick else (100, 5)
    _timed(1, cfg.seed, folder)  # warm up the task, the agent and rerun (import, first file)
    plain, logged = [], []
    for _ in range(repeats):  # interleaved, best of each: the machine's load drifts
        plain.append(_timed(episodes, cfg.seed, None))
        logged.append(_timed(episodes, cfg.seed, folder))
    what = f"{TASK} bang-bang, {episodes} episodes"
    note = "goal: with/without <= 1.2x (speed >= 0.83x); bang-bang until Fitted R-MAX lands"
    return [
        BenchRow(
            "replay",
            f"{what}, wall",
            min(t.wall for t in logged),
            min(t.wall for t in plain),
            "s",
            "the same run without --rerun",
            higher_is_better=False,
            note=note,
        ),
        BenchRow(
            "replay",
            f"{what}, CPU",
            min(t.cpu for t in logged),
            min(t.cpu for t in plain),
            "s",
            "the same run without --rerun",
            higher_is_better=False,
            note="all threads; steadier than wall time on a loaded machine",
        ),
    ]
