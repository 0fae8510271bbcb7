"""`timbrel bench agent`: Fitted R-MAX milliseconds per step, next to a naive learner in the same run.

For each task: a fixed-seed run of N episodes with the incremental model and
the warm prioritized planner (ours), then, continuing from the same agent, a
few steps of the naive learner: every row rebuilt by brute force and plain
Gauss-Seidel value iteration over all states (warm-started from the current
V, which favours the baseline) to the same 0.01 residual. Times are CPU
seconds of this process (`time.process_time`), so that other work on a shared
machine does not inflate them; wall-clock medians are printed alongside.
Every timing row also gives the mean and the total (the CPU seconds the run
took), which a median hides: planning is heavy on a few steps.
Peak memory is the tracemalloc peak (NumPy arrays) while building the agent
and running its first episode.

Two rows compare with the original C++ code, which cannot run here: its
figures are constants measured once on this machine (docs/reproduction.md),
labelled so. `original` on mc2d-standard: mean CPU per step over 100
episodes against its 0.334 ms. `timbrel bench memory`, `original` on mc3d:
the peak resident memory of a fresh process running a trial
(`trial_memory`) against its 4.2 GB, and the same trial with Figure 4a's
source against it without, in the same run.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.averager import nearest_first
from pipeline.agents.fitted_rmax.buckets import BUCKET_CELLS, BucketIndex, nearest_first_at
from pipeline.bench.sarsa import sarsa_rows
from pipeline.bench.table import BenchConfig, BenchRow, Spread, register_bench
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec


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
    """Also run with `--quick` (the 3D original preset is large: not in smoke runs)."""
    cpp_ms: float = 0.0
    """The C++ code's mean CPU ms per step on this case, measured once (docs/reproduction.md); 0: none."""


CASES = (
    AgentCase("mc3d", "paper", 20, 1, 3, "goal <= 2 ms/step median"),
    AgentCase("mc2d-standard", "mc2d", 40, 2, 20),
    AgentCase("mc2d-standard", "original", 100, 2, 10, cpp_ms=0.334),
    AgentCase("mc3d", "original", 4, 1, 1, "C++ original 12.5-13.7 ms/step", in_quick=False),
)
CPP = "C++, measured once (docs/reproduction.md)"
"""How the rows against the original C++ code name their baseline."""
CPP_PEAK_GIB = 4.2e9 / 2**30
"""The C++ code's peak memory on mc3d at its defaults: 4.2 GB (docs/reproduction.md)."""
MEMORY_EPISODES = 10
"""Episodes of the mc3d `original` trial whose peak memory is measured (not with `--quick`)."""
DISCOUNT = AgentCase("mc2d-standard", "mc2d", 40, 2, 0)
"""The case timed at gamma = `GAMMA` and at gamma = 1 in one run (`discount_rows`)."""
GAMMA = 0.99
"""The discount of that row."""
LINE4 = np.zeros(4)
"""Scaled periods of four variables none of which wraps (the act query's)."""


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


@dataclass
class _Timings:
    """CPU and wall seconds per step of our run, then of the naive learner continuing from it."""

    cpu: list[float]
    wall: list[float]
    backups: int
    naive_cpu: list[float]
    naive_backups: int
    peak_mib: float


def _time(case: AgentCase, cfg: BenchConfig, options: dict[str, object] | None = None) -> _Timings:
    spec = tasks.get_spec(case.task)
    episodes = case.quick_episodes if cfg.quick else case.episodes
    tracemalloc.start()
    agent = make_agent("fitted-rmax", spec, cfg.seed, {"preset": case.preset, **(options or {})})
    assert isinstance(agent, FittedRMaxAgent)
    env = tasks.make(case.task, seed=cfg.seed)
    t = _Timings([], [], 0, [], 0, 0.0)
    for episode in range(episodes):
        state, _ = env.reset(seed=cfg.seed if episode == 0 else None)
        done = False
        while not done:
            state, done, c, w, _ = _step(agent, env, state, naive=False)
            t.cpu.append(c)
            t.wall.append(w)
        t.backups += int(agent.end_episode()["backups"])
        if episode == 0:
            t.peak_mib = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
    state, _ = env.reset()
    for _ in range(2 if cfg.quick else case.naive_steps):
        state, done, c, _w, b = _step(agent, env, state, naive=True)
        t.naive_cpu.append(c)
        t.naive_backups += b
        if done:
            state, _ = env.reset()
    return t


def _run(case: AgentCase, cfg: BenchConfig) -> list[BenchRow]:
    t = _time(case, cfg)
    episodes, steps, naive_steps = (
        case.quick_episodes if cfg.quick else case.episodes,
        len(t.cpu),
        len(t.naive_cpu),
    )
    ours, naive, wall = Spread.of(t.cpu, 1000.0), Spread.of(t.naive_cpu, 1000.0), Spread.of(t.wall, 1000.0)
    p95, naive_p95 = (1000 * float(np.percentile(c, 95)) for c in (t.cpu, t.naive_cpu))
    what, label = f"{case.task} {case.preset}", f"naive rebuild + full VI ({naive_steps} steps)"
    note = f"{case.note + '; ' if case.note else ''}{episodes} episodes, {steps} steps; CPU time"
    wall_note = f"wall: median {wall.median:.3g} ms, total {wall.total:.1f} s"
    rows = [
        BenchRow("agent", f"{what} median", ours.median, naive.median, "ms/step", label, False, note,
                 ours, naive),
        BenchRow("agent", f"{what} p95", p95, naive_p95, "ms/step", label, False, wall_note, ours, naive),
        BenchRow("agent", f"{what} backups", t.backups / steps, t.naive_backups / naive_steps, "backups/step",
                 label, False, "state-action backups per step"),
        BenchRow("agent", f"{what} peak memory", t.peak_mib, t.peak_mib, "MiB", "same arrays", False,
                 "tracemalloc peak, agent + first episode"),
    ]  # fmt: skip
    if case.cpp_ms and episodes == case.episodes:
        cpp_note = "CPU, the mean (planning steps included); goal <= 0.5x the C++ (speed >= 2x)"
        rows.append(BenchRow("agent", f"{what} mean, {episodes} episodes", ours.mean, case.cpp_ms, "ms/step",
                             CPP, False, cpp_note, ours))  # fmt: skip
    return rows


PAIRS = (("cartpole", "cartpole-long"), ("acrobot-light", "acrobot"), ("mc2d-standard", "gym-mountaincar"))
"""Task families beyond the paper's: each target timed without a source and with one from its partner."""
PAIR_EPISODES = (2, 10)
"""Target episodes of each `PAIRS` run: with `--quick`, without."""
PAIR_SOURCE_EPISODES = (2, 20)
"""Source episodes (Fitted R-MAX alone on the source task) of each `PAIRS` run: with `--quick`, without."""


def _time_pair(target: TaskSpec, source: InstanceSource | None, episodes: int, seed: int) -> list[float]:
    """CPU seconds of each step of Fitted R-MAX (the target's default settings) on `target`."""
    agent = make_agent("fitted-rmax", target, seed, None, source)
    env = tasks.make(target, seed=seed)
    cpu: list[float] = []
    for episode in range(episodes):
        state, _ = env.reset(seed=seed if episode == 0 else None)
        done = False
        while not done:
            c0 = time.process_time()
            action = agent.act(state)
            next_state, reward, term, trunc, _ = env.step(action)
            agent.observe(Transition(state, action, float(reward), next_state, bool(term), bool(trunc)))
            cpu.append(time.process_time() - c0)
            state, done = next_state, bool(term or trunc)
        agent.end_episode()
    return cpu


def pair_rows(cfg: BenchConfig) -> list[BenchRow]:
    """CPU ms per step on the new task families: each target with a source from its partner task against
    the same target without one, in this run (median, mean and total)."""
    from pipeline.experiments.target_data import learn_alone
    from pipeline.transfer import SourceIndex
    from pipeline.transfer.mapping import find_mapping

    episodes, source_episodes = PAIR_EPISODES[not cfg.quick], PAIR_SOURCE_EPISODES[not cfg.quick]
    rows: list[BenchRow] = []
    for source_task, target_task in PAIRS:
        target, source_spec = tasks.get_spec(target_task), tasks.get_spec(source_task)
        instances = learn_alone(source_spec, source_episodes, cfg.seed)
        index = SourceIndex(find_mapping(source_spec, target), instances)
        alone = _time_pair(target, None, episodes, cfg.seed)
        transfer = _time_pair(target, index, episodes, cfg.seed)
        ours, base = Spread.of(transfer, 1000.0), Spread.of(alone, 1000.0)
        what, label = f"{target_task} from {source_task}", "no transfer, this run"
        note = (
            f"{episodes} episodes each ({len(transfer)} steps with the source, {len(alone)} without), "
            f"source: {len(instances.state)} instances of {source_episodes} episodes; CPU time"
        )
        rows += [
            BenchRow("agent", f"{what} median", ours.median, base.median, "ms/step", label, False, note,
                     ours, base),
            BenchRow("agent", f"{what} mean", ours.mean, base.mean, "ms/step", label, False, note,
                     ours, base),
        ]  # fmt: skip
    return rows


def discount_rows(cfg: BenchConfig) -> list[BenchRow]:
    """CPU ms per step of the same case planned with gamma = `GAMMA` (V_max = 0, floor -1 / (1 - gamma))
    and with gamma = 1, one after the other in this run (the runs take their own paths)."""
    case = DISCOUNT
    discounted, plain = _time(case, cfg, {"discount": GAMMA}), _time(case, cfg)
    ours, base = Spread.of(discounted.cpu, 1000.0), Spread.of(plain.cpu, 1000.0)
    episodes = case.quick_episodes if cfg.quick else case.episodes
    what, label = f"{case.task} {case.preset} gamma {GAMMA:g}", "gamma = 1, this run"
    note = (
        f"{episodes} episodes each: {len(discounted.cpu)} steps at gamma {GAMMA:g}, {len(plain.cpu)} at 1; "
        "CPU time"
    )
    backups = (discounted.backups / len(discounted.cpu), plain.backups / len(plain.cpu))
    return [
        BenchRow(
            "agent", f"{what} median", ours.median, base.median, "ms/step", label, False, note, ours, base
        ),
        BenchRow("agent", f"{what} mean", ours.mean, base.mean, "ms/step", label, False, note, ours, base),
        BenchRow(
            "agent",
            f"{what} backups",
            *backups,
            "backups/step",
            label,
            False,
            "state-action backups per step",
        ),
    ]


def trial_memory(task: str, preset: str, episodes: int, seed: int, sources: str = "") -> dict[str, float]:
    """Run one trial in this process; its peak resident memory and tracemalloc peak (GiB), CPU seconds.

    With `sources` (a folder), the trial is Figure 4a's TIMBREL (100 mc2d-standard episodes, recorded
    there first if absent: `memory_source`), the source's index built in this process too.
    """
    from pipeline.core.loop import run_trial

    source = memory_source(seed, sources) if sources else None
    tracemalloc.start()
    options = {"preset": preset, **({"transfer_guard": "none"} if source is not None else {})}
    agent = make_agent("fitted-rmax", tasks.get_spec(task), seed, options, source)
    start = time.process_time()
    steps = sum(r.steps for r in run_trial(tasks.make(task), agent, episodes, seed))
    cpu = time.process_time() - start
    traced = tracemalloc.get_traced_memory()[1]
    return {"rss_gib": peak_rss() / 2**30, "traced_gib": traced / 2**30, "cpu_s": cpu, "steps": steps}


def peak_rss() -> float:
    """This process's peak resident memory in bytes: `VmHWM`, which starts afresh at exec. (`ru_maxrss`
    does not: a child started by a process of 0.2 GiB reports at least 0.2 GiB.)"""
    try:
        with open("/proc/self/status") as status:
            line = next(x for x in status if x.startswith("VmHWM:"))
        return float(line.split()[1]) * 1024  # kB
    except (OSError, StopIteration):  # not Linux
        return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)


def memory_source(seed: int, sources: str) -> InstanceSource | None:
    """Figure 4a's source for mc3d (100 mc2d-standard episodes of `seed`), recorded into `sources`
    unless it is there, and indexed as a trial indexes it."""
    from pipeline.experiments.paper import FIG4A
    from pipeline.experiments.trials import TrialJob, source_for

    cond = next(c for c in FIG4A.conditions if c.transfers)
    return source_for(TrialJob(cond, 0, seed, Path(sources) / "trial", Path(sources)))


def _child(code: str) -> dict[str, float]:
    """Run `code` (which prints one JSON object last) in a fresh Python; its object."""
    done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def memory_rows(cfg: BenchConfig) -> list[BenchRow]:
    """mc3d `original`: the peak memory of a fresh process running a trial, against the C++ code's;
    then the same trial with a source (Figure 4a's TIMBREL), against the one without, in this run."""
    episodes, seed = MEMORY_EPISODES, cfg.seed
    run = "import json; from pipeline.bench.agent import trial_memory, memory_source; "
    got = _child(run + f"print(json.dumps(trial_memory('mc3d', 'original', {episodes}, {seed})))")
    note = (
        f"goal <= 1 GiB; peak RSS of a process running {episodes} episodes ({got['steps']} steps, "
        f"{got['cpu_s']:.0f} s CPU); NumPy arrays (tracemalloc) {got['traced_gib']:.2f} GiB"
    )
    rows = [
        BenchRow("memory", "mc3d original peak memory", got["rss_gib"], CPP_PEAK_GIB, "GiB", CPP, False, note)
    ]
    with tempfile.TemporaryDirectory(prefix="timbrel-bench-") as tmp:
        _child(run + f"memory_source({seed}, {tmp!r}); print('{{}}')")  # recorded in a process of its own
        measure = f"trial_memory('mc3d', 'original', {episodes}, {seed}, {tmp!r})"
        src = _child(run + f"print(json.dumps({measure}))")
    note = (
        f"goal <= 1 GiB; the same trial with Figure 4a's 100-episode mc2d-standard source "
        f"({src['steps']} steps, {src['cpu_s']:.0f} s CPU); NumPy arrays {src['traced_gib']:.2f} GiB"
    )
    rows.append(BenchRow("memory", "mc3d original peak memory, with a source", src["rss_gib"], got["rss_gib"],
                         "GiB", "no source, this run", False, note))  # fmt: skip
    return rows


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
    index = tuple(BucketIndex.of(states, len(states), m).arrays())
    qs = states[rng.integers(0, len(states), queries)] + rng.normal(0, 0.005, (queries, 4))
    b2, mf, k = 0.4**2, 0.1, 12
    idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)

    def bucket() -> None:
        for q in qs:
            dist[:] = np.inf
            nearest_first_at(q, states, index, m, b2, mf, 0.0, idx, dist, LINE4)

    def brute() -> None:
        for q in qs:
            dist[:] = np.inf
            nearest_first(q, states, len(states), b2, mf, 0.0, idx, dist, LINE4)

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
    """Ms per step, backups per step and memory of Fitted R-MAX on mc3d and mc2d-standard, the discount's
    cost, the new task families with and without a source (`pair_rows`); then
    microseconds per step of the Sarsa(lambda)/CMAC baseline (`bench_sarsa.py`)."""
    rows: list[BenchRow] = [_act_query_row(cfg)]
    for case in CASES:
        if case.in_quick or not cfg.quick:
            rows.extend(_run(case, cfg))
    return [*rows, *discount_rows(cfg), *pair_rows(cfg), *sarsa_rows(cfg)]


def quick_memory_row(cfg: BenchConfig) -> BenchRow:
    """`--quick`: the same measurement on a 2-episode mc2d-standard `original` trial, against a process
    that only imports this module (the 17^4 grid and the source's recording take minutes)."""
    run = "import json; from pipeline.bench.agent import trial_memory; "
    got = _child(run + f"print(json.dumps(trial_memory('mc2d-standard', 'original', 2, {cfg.seed})))")
    bare = _child("import json; from pipeline.bench.agent import peak_rss; "
                  "print(json.dumps({'rss_gib': peak_rss() / 2**30}))")  # fmt: skip
    note = f"--quick: mc2d-standard, not the mc3d rows ({got['steps']} steps)"
    return BenchRow("memory", "mc2d original peak memory", got["rss_gib"], bare["rss_gib"], "GiB",
                    "python importing pipeline.bench.agent", False, note)  # fmt: skip


@register_bench("memory")
def bench_memory(cfg: BenchConfig) -> list[BenchRow]:
    """Peak memory of mc3d `original` trials, without and with a source (`--quick`: one small
    mc2d-standard trial instead, `quick_memory_row`)."""
    return [quick_memory_row(cfg)] if cfg.quick else memory_rows(cfg)
