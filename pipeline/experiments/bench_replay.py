"""`timbrel bench replay`: the cost of logging a run to rerun.

The same fixed agent runs the same episodes twice in this process, without
hooks and with a `replay.RerunLogger` writing a `.rrd` file; the row is the
wall time of both and their ratio (goal: logging costs at most 1.2x, i.e. the
printed speed is >= 0.83x).

For now the agent is the bang-bang policy, whose steps cost almost nothing, so
this is a worst case for the logger's share; once Fitted R-MAX is merged it
should replace it (the issue's goal is about learning time).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from pipeline import tasks
from pipeline.agents.simple import BangBangAgent
from pipeline.experiments.bench import BenchConfig, BenchRow, register_bench
from pipeline.experiments.runner import RunHook, run_trial

TASK = "mc2d-standard"


def _timed_run(episodes: int, seed: int, hooks: Sequence[RunHook]) -> float:
    spec = tasks.get_spec(TASK)
    env = tasks.make(TASK, seed=seed)
    start = time.perf_counter()
    for _ in run_trial(env, BangBangAgent(spec), episodes, seed, hooks):
        pass
    return time.perf_counter() - start


def _logged_run(episodes: int, seed: int, folder: Path) -> float:
    from replay import open_logger

    start = time.perf_counter()
    with open_logger(folder / "bench.rrd", tasks.get_spec(TASK)) as logger:
        _timed_run(episodes, seed, [logger])
    return time.perf_counter() - start


@register_bench("replay")
def bench_replay(cfg: BenchConfig) -> list[BenchRow]:
    with tempfile.TemporaryDirectory() as folder:
        return measure(cfg, Path(folder))


def measure(cfg: BenchConfig, folder: Path) -> list[BenchRow]:
    """The benchmark, writing its recording to `folder / "bench.rrd"`."""
    episodes, repeats = (3, 1) if cfg.quick else (100, 3)
    _timed_run(1, cfg.seed, [])  # warm up the task and the agent
    _logged_run(1, cfg.seed, folder)  # warm up rerun (import, first file)
    plain = min(_timed_run(episodes, cfg.seed, []) for _ in range(repeats))
    logged = min(_logged_run(episodes, cfg.seed, folder) for _ in range(repeats))
    return [
        BenchRow(
            bench="replay",
            what=f"{TASK} bang-bang, {episodes} episodes",
            ours=logged,
            baseline=plain,
            unit="s",
            baseline_name="the same run without --rerun",
            higher_is_better=False,
            note="goal: with/without <= 1.2x (speed >= 0.83x); bang-bang until Fitted R-MAX lands",
        )
    ]
