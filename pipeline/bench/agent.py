"""`timbrel bench agent`: Fitted R-MAX milliseconds per step, next to a naive learner in the same run.

For each task: a fixed-seed run of N episodes with the incremental model and
the warm prioritized planner (ours), then, continuing from the same agent, a
few steps of the naive learner: every row rebuilt by brute force and plain
Gauss-Seidel value iteration over all states (warm-started from the current
V, which favours the baseline) to the same 0.01 residual. Times are CPU
seconds of this process (`time.process_time`), so that other work on a shared
machine does not inflate them; wall-clock medians are printed alongside.
Peak memory is the tracemalloc peak (NumPy arrays) while building the agent
and running its first episode.
"""

from __future__ import annotations

import time
import tracemalloc
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.agents.averager import nearest_first
from pipeline.agents.buckets import BucketIndex, bucket_nearest_first
from pipeline.agents.fitted_rmax import FittedRMaxAgent
from pipeline.agents.model import BUCKET_CELLS
from pipeline.bench.sarsa import sarsa_rows
from pipeline.bench.table import BenchConfig, BenchRow, register_bench
from pipeline.core.agent import Transition


@dataclass(frozen=True)
class AgentCase:
    """One task and preset to time."""

    task: str
    preset: str
    episodes: int
    quick_episodes: int
    naive_steps: int
    note: str = ""
    in_quick: bool = True
    """Also run with `--quick` (the 3D original preset allocates 2.7 GiB: not in smoke runs)."""


CASES = (
    AgentCase("mc3d", "paper", 20, 1, 3, "goal <= 2 ms/step median"),
    AgentCase("mc2d-standard", "mc2d", 40, 2, 20),
    AgentCase("mc2d-standard", "original", 40, 2, 10, "C++ original ~0.5 ms/step"),
    AgentCase("mc3d", "original", 4, 1, 1, "C++ original ~12 ms/step, 4 GB", in_quick=False),
)


def _step(
    agent: FittedRMaxAgent, env: gym.Env, state: np.ndarray, naive: bool
) -> tuple[np.ndarray, bool, float, float, int]:
    """One act + observe; returns (next state, episode over, cpu seconds, wall seconds, naive backups)."""
    c0, w0 = time.process_time(), time.perf_counter()
    action = agent.act(state)
    next_state, reward, term, trunc, _ = env.step(action)
    t = Transition(state, action, float(reward), next_state, bool(term), bool(trunc))
    backups = 0
    if naive:
        agent.model.add(t.state, t.action, t.reward, t.next_state, t.terminated)
        backups = agent.plan_naive()
    else:
        agent.observe(t)
    done = bool(term or trunc)
    return next_state, done, time.process_time() - c0, time.perf_counter() - w0, backups


def _run(case: AgentCase, cfg: BenchConfig) -> list[BenchRow]:
    spec = tasks.get_spec(case.task)
    episodes = case.quick_episodes if cfg.quick else case.episodes
    naive_steps = 2 if cfg.quick else case.naive_steps
    tracemalloc.start()
    agent = make_agent("fitted-rmax", spec, cfg.seed, {"preset": case.preset})
    assert isinstance(agent, FittedRMaxAgent)
    env = tasks.make(case.task, seed=cfg.seed)
    cpu, wall, backups = [], [], 0
    for episode in range(episodes):
        state, _ = env.reset(seed=cfg.seed if episode == 0 else None)
        done = False
        while not done:
            state, done, c, w, _ = _step(agent, env, state, naive=False)
            cpu.append(c)
            wall.append(w)
        backups += int(agent.end_episode()["backups"])
        if episode == 0:
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
    naive_cpu, naive_backups = [], 0
    state, _ = env.reset()
    for _ in range(naive_steps):
        state, done, c, _w, b = _step(agent, env, state, naive=True)
        naive_cpu.append(c)
        naive_backups += b
        if done:
            state, _ = env.reset()
    ms = 1000 * np.asarray(cpu)
    naive_ms = 1000 * np.median(naive_cpu)
    what = f"{case.task} {case.preset}"
    label = f"naive rebuild + full VI ({naive_steps} steps)"
    wall_note = f"wall median {1000 * np.median(wall):.3g} ms; {episodes} episodes, {len(ms)} steps"
    return [
        BenchRow("agent", f"{what} median", float(np.median(ms)), naive_ms, "ms/step", label, False,
                 f"{case.note + '; ' if case.note else ''}{wall_note}"),
        BenchRow("agent", f"{what} p95", float(np.percentile(ms, 95)), naive_ms, "ms/step", label, False),
        BenchRow("agent", f"{what} backups", backups / len(ms), naive_backups / naive_steps, "backups/step",
                 label, False, "state-action backups per step"),
        BenchRow("agent", f"{what} peak memory", peak, peak, "MiB", "same arrays", False,
                 "tracemalloc peak, agent + first episode"),
    ]  # fmt: skip


def _act_query_row(cfg: BenchConfig) -> BenchRow:
    """The nearest-first query at a continuous state (acting), bucket index vs brute force.

    Late in a run acting dominates a step: one query per action over that action's instances.
    Synthetic mc3d-like data: `n` instances in tight clusters along random paths in the scaled 4D
    state (as a learned trajectory revisits its states), queried near them, with the paper's
    b = 0.4 and minFraction 0.1; both give the same answer (tested).
    """
    n, queries = (2_000, 20) if cfg.quick else (40_000, 300)
    rng = np.random.default_rng(cfg.seed)
    paths = np.cumsum(rng.normal(0, 0.01, (40, n // 40, 4)), axis=1) + rng.random((40, 1, 4))
    states = np.clip(paths.reshape(-1, 4), 0.0, 1.0)
    m = BUCKET_CELLS[4]
    index = BucketIndex.of(states, len(states), m).arrays()
    qs = states[rng.integers(0, len(states), queries)] + rng.normal(0, 0.005, (queries, 4))
    b2, mf, k = 0.4**2, 0.1, 12
    idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)

    def bucket() -> None:
        for q in qs:
            dist[:] = np.inf
            bucket_nearest_first(q, states, index, m, b2, mf, 0.0, idx, dist)

    def brute() -> None:
        for q in qs:
            dist[:] = np.inf
            nearest_first(q, states, len(states), b2, mf, 0.0, idx, dist)

    bucket()  # compile both
    brute()
    times = {}
    for name, fn in (("bucket", bucket), ("brute", brute)):
        start = time.process_time()
        fn()
        times[name] = 1e6 * (time.process_time() - start) / queries
    return BenchRow("agent", f"act query, {n} instances (4D)", times["bucket"], times["brute"], "us/query",
                    "brute-force nearest first", False, "one action; a step asks one per action")  # fmt: skip


@register_bench("agent")
def bench_agent(cfg: BenchConfig) -> list[BenchRow]:
    """Ms per step, backups per step and memory of Fitted R-MAX on mc3d and mc2d-standard; then
    microseconds per step of the Sarsa(lambda)/CMAC baseline (`sarsa.py`)."""
    rows: list[BenchRow] = [_act_query_row(cfg)]
    for case in CASES:
        if case.in_quick or not cfg.quick:
            rows.extend(_run(case, cfg))
    return rows + sarsa_rows(cfg)
