"""`timbrel bench replay`: the cost of logging a run to rerun (`--rerun FILE.rrd`).

The same agent runs the same episodes in this process, without hooks and with
a `replay.RerunLogger` writing a `.rrd` file, interleaved, best of 5; the rows
are the wall time and the CPU time (all threads) of both and their ratio
(goal: logging costs at most 1.2x, i.e. the printed speed is >= 0.83x).

Two agents: Fitted R-MAX learning from scratch (the goal is about
learning time; its value function and status maps are drawn every episode),
and the bang-bang policy, whose steps cost almost nothing: the worst case for
the logger's share.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.bench.table import BenchConfig, BenchRow, register_bench
from pipeline.core.agent import Agent
from pipeline.core.loop import RunHook, run_trial

TASK = "mc2d-standard"


@dataclass(frozen=True)
class Case:
    """One agent of the benchmark."""

    agent: str
    """Agent name in `pipeline.agents.AGENTS` (made fresh, with its task defaults, for every run)."""
    episodes: int
    """Episodes per run."""
    quick_episodes: int
    """Episodes per run with `--quick`."""


CASES: tuple[Case, ...] = (Case("fitted-rmax", 20, 1), Case("bang-bang", 100, 3))
"""The agents measured, Fitted R-MAX first (the row the goal is about)."""


@dataclass(frozen=True)
class Timing:
    """Wall-clock and CPU seconds of one run (CPU: every thread of the process, rerun's included)."""

    wall: float
    cpu: float


def _timed(make: Callable[[], Agent], episodes: int, seed: int, path: Path | None) -> Timing:
    """A fresh agent run without hooks, or logged to `path` (file closed included); agent made untimed."""
    from replay import open_logger

    spec = tasks.get_spec(TASK)
    agent, env = make(), tasks.make(TASK, seed=seed)
    wall, cpu = time.perf_counter(), time.process_time()
    if path is None:
        _run(env, agent, episodes, seed, [])
    else:
        with open_logger(path, spec, agent=agent) as logger:
            _run(env, agent, episodes, seed, [logger])
    return Timing(time.perf_counter() - wall, time.process_time() - cpu)


def _run(env: gym.Env, agent: Agent, episodes: int, seed: int, hooks: Sequence[RunHook]) -> None:
    for _ in run_trial(env, agent, episodes, seed, hooks):
        pass


@register_bench("replay")
def bench_replay(cfg: BenchConfig) -> list[BenchRow]:
    with tempfile.TemporaryDirectory() as folder:
        return measure(cfg, Path(folder))


def measure(cfg: BenchConfig, folder: Path) -> list[BenchRow]:
    """The benchmark, writing its recordings to `folder / "bench-<agent>.rrd"`."""
    return [row for case in CASES for row in _measure_case(cfg, case, folder / f"bench-{case.agent}.rrd")]


def _measure_case(cfg: BenchConfig, case: Case, path: Path) -> list[BenchRow]:
    episodes, repeats = (case.quick_episodes, 1) if cfg.quick else (case.episodes, 5)
    spec = tasks.get_spec(TASK)

    def make() -> Agent:
        return make_agent(case.agent, spec, cfg.seed)

    _timed(make, 1, cfg.seed, path)  # warm up the task, the agent (numba) and rerun (import, first file)
    plain, logged = [], []
    for _ in range(repeats):  # interleaved, best of each: the machine's load drifts
        plain.append(_timed(make, episodes, cfg.seed, None))
        logged.append(_timed(make, episodes, cfg.seed, path))
    what = f"{TASK} {case.agent}, {episodes} episodes"
    return [
        BenchRow(
            "replay",
            f"{what}, wall",
            min(t.wall for t in logged),
            min(t.wall for t in plain),
            "s",
            "the same run without --rerun",
            higher_is_better=False,
            note="goal: with/without <= 1.2x (speed >= 0.83x)",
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
