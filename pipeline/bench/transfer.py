"""`timbrel bench transfer`: the source index against plain k-d tree and brute-force baselines.

Rows, all measured in this process on the same synthetic source:
- index ready: `SourceIndex` plus `warm()` (every tree of every mapped action)
  for 1,000,000 mc2d-like tuples, against one plain `cKDTree` over all their
  scaled states. Goal: <= 2 s.
- index memory: resident memory the ready index adds, against the plain tree.
- query throughput: translated `Neighbours` (k = 20, both alternatives) for a
  batch of mc3d states, against raw `cKDTree.query` of the same projections
  on the plain tree (the cost of action filtering, merging and translating),
  and against a brute-force NumPy search over one action's instances.
- CPU per step, with and without transfer (`per_step_rows`): Fitted R-MAX
  on mc3d with a 100-episode source recorded by Fitted R-MAX on
  mc2d-standard, the two runs episode by episode in turn, over the first 20
  episodes (where the source is used most: the worst case); a third run in
  turn with the relevance guard (`transfer_guard=relevance`), against the
  first (the default guard, which never acts on this source: the paper's
  TIMBREL step for step). With `--full`,
  12 seeds (each its own source) of whole 1000-episode trials, as Figure 4a,
  timed over their first 20 episodes and over the whole trials (what the
  paper's "about 2x" compares): about an hour. `--quick` skips it (one
  Fitted R-MAX episode alone takes seconds).
"""

from __future__ import annotations

import gc
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from pipeline.agents.base import make_agent
from pipeline.bench.table import BenchConfig, BenchRow, Spread, register_bench
from pipeline.core.instances import InstanceSource
from pipeline.core.loop import run_trial
from pipeline.experiments.target_data import Collect
from pipeline.tasks import get_spec, make
from pipeline.tasks.mountain_car import PHYSICS
from pipeline.tasks.physics import step_dynamics
from pipeline.transfer import SourceIndex, SourceInstances, StateAlternative, find_mapping

SOURCE_TASK, TARGET_TASK = "mc2d-standard", "mc3d"
RELEVANCE = {"transfer_guard": "relevance"}
"""The third run's options: TIMBREL with the relevance guard (`pipeline/agents/fitted_rmax/relevance.py`)."""
FITTED_RMAX = "fitted-rmax"
"""Registry name of the Fitted R-MAX agent (another branch)."""
"""Module whose import registers it; the per-step rows are skipped while it is missing."""


@dataclass(frozen=True)
class Sizes:
    """How big each measurement is."""

    tuples: int = 1_000_000
    """Source tuples (a million: a large recorded source)."""
    cars: int = 2000
    """Cars simulated side by side to generate them."""
    grid: int = 8
    """Query states per target variable: grid**4 states per batch."""
    brute_queries: int = 20
    """Query states for the brute-force baseline."""
    repeats: int = 3
    """Best of this many timings."""
    source_episodes: int = 100
    """Per-step rows: source episodes recorded by Fitted R-MAX."""
    target_episodes: int = 20
    """Per-step rows: the first mc3d episodes with and without transfer, where the source is used most."""
    trial_episodes: int = 20
    """Per-step rows: episodes per trial (`FULL`: a whole trial of Figure 4a, 1000)."""
    seeds: int = 1
    """Per-step rows: trials, seeds 0, 1, ... (each its own source, as in Figure 4a)."""
    per_step: bool = True
    """Run the per-step rows (a Fitted R-MAX episode takes tens of seconds even when tiny)."""


QUICK = Sizes(
    tuples=10_000,
    cars=100,
    grid=3,
    brute_queries=3,
    repeats=1,
    source_episodes=1,
    target_episodes=1,
    trial_episodes=1,
    per_step=False,
)
FULL = Sizes(trial_episodes=1000, seeds=12)
"""`--full`: Figure 4a's 12 trials of 1000 episodes, with and without transfer."""


def synthetic_source(n: int, cars: int, seed: int) -> SourceInstances:
    """n mc2d-standard tuples: `cars` cars from random states under a random policy, restarted at the goal."""
    task = get_spec(SOURCE_TASK)
    rng = np.random.default_rng(seed)
    steps = -(-n // cars)
    physics = PHYSICS[SOURCE_TASK]
    push = np.array([p[0] for p in physics.pushes])
    goal = dict(task.goal or ())
    state = np.empty((steps * cars, 2))
    next_state = np.empty_like(state)
    action = rng.integers(0, task.n_actions, steps * cars)
    terminated = np.zeros(steps * cars, dtype=bool)
    p, v = rng.uniform(task.low[0], task.high[0], cars), rng.uniform(task.low[1], task.high[1], cars)
    for t in range(steps):
        rows = slice(t * cars, (t + 1) * cars)
        state[rows, 0], state[rows, 1] = p, v
        p, v = step_dynamics(p, v, push[action[rows]], physics.force, physics.gravity)
        next_state[rows, 0], next_state[rows, 1] = p, v
        done = p >= goal.get("x", np.inf)
        terminated[rows] = done
        p = np.where(done, rng.uniform(-0.6, -0.4, cars), p)
        v = np.where(done, 0.0, v)
    return SourceInstances(task, state[:n], action[:n], -np.ones(n), next_state[:n], terminated[:n])


def _rss() -> float:
    """Resident memory of this process in bytes (Linux), or nan."""
    try:
        with open("/proc/self/statm") as f:
            return float(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return float("nan")


def _best(fn: Callable[[], object], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        gc.collect()
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _held(build: Callable[[], object]) -> float:
    """Resident bytes a freshly built object adds while it is alive (MB)."""
    gc.collect()
    before = _rss()
    kept = build()
    added = _rss() - before
    del kept
    gc.collect()
    return added / 1e6


def _ready_index(source: SourceInstances) -> SourceIndex:
    index = SourceIndex(find_mapping(source.task, get_spec(TARGET_TASK)), source)
    index.warm()
    return index


def _plain_tree(source: SourceInstances) -> cKDTree:
    return cKDTree(source.task.scale(source.state))


def _query_states(grid: int) -> np.ndarray:
    target = get_spec(TARGET_TASK)
    axes = [np.linspace(lo, hi, grid) for lo, hi in zip(target.low, target.high, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, target.n_dims)


def _memory_note(source: SourceInstances, *added_mb: float) -> str:
    note = f"source states {2 * source.state.nbytes / 1e6:.0f} MB"
    if not any(added_mb):
        note += "; too small to show in resident memory (whole pages): try without --quick"
    return note


def build_rows(source: SourceInstances, sizes: Sizes) -> list[BenchRow]:
    ours = _best(lambda: _ready_index(source), sizes.repeats)
    plain = _best(lambda: _plain_tree(source), sizes.repeats)
    mem_ours, mem_plain = _held(lambda: _ready_index(source)), _held(lambda: _plain_tree(source))
    n, plain_name = f"{source.n:,} tuples", "one cKDTree over all states"
    return [
        BenchRow("transfer", f"index ready, {n}", ours, plain, "s", plain_name, False, "goal <= 2 s"),
        BenchRow("transfer", f"index memory, {n}", mem_ours, mem_plain, "MB", plain_name, False,
                 _memory_note(source, mem_ours, mem_plain)),
    ]  # fmt: skip


def query_rows(source: SourceInstances, sizes: Sizes, seed: int) -> list[BenchRow]:
    index, plain, target = _ready_index(source), _plain_tree(source), get_spec(TARGET_TASK)
    xs, k = _query_states(sizes.grid), 20
    alternatives = index.mapping.alternatives

    def ours() -> None:
        for a in range(target.n_actions):
            index.neighbours(xs, a, k)

    def raw() -> None:
        for _ in range(target.n_actions):
            for alt in alternatives:
                plain.query(target.scale(xs)[:, alt.target_columns], k=k)

    per_batch = target.n_actions * len(xs)
    t_ours, t_raw = _best(ours, sizes.repeats), _best(raw, sizes.repeats)
    rng = np.random.default_rng(seed)
    few = xs[rng.choice(len(xs), sizes.brute_queries, replace=False)]
    t_brute = _best(lambda: _brute_force(source, index.mapping.alternatives, few, k), 1)
    t_few = _best(lambda: index.neighbours(few, 0, k), sizes.repeats)
    # One state per call, a new one every call: the index reuses its last answer for the same state
    # (target actions sharing a source action), which would time a dictionary lookup.
    calls = min(50 * sizes.brute_queries, len(xs))
    ones = [xs[c : c + 1] for c in range(calls)]
    t_one = _best(
        lambda: [index.neighbours(ones[c], c % target.n_actions, k) for c in range(calls)], sizes.repeats
    )
    plain_one = [target.scale(one)[:, alt.target_columns] for one in ones for alt in alternatives]
    t_one_raw = _best(lambda: [plain.query(q, k=k) for q in plain_one], sizes.repeats)
    return [
        BenchRow(
            "transfer",
            f"query, {len(xs):,} states x {target.n_actions} actions",
            per_batch / t_ours,
            per_batch / t_raw,
            "states/s",
            "raw cKDTree.query, no action or translation",
            note=f"k = {k}, {len(alternatives)} alternatives",
        ),
        BenchRow(
            "transfer",
            f"query, {len(few)} states",
            len(few) / t_few,
            len(few) / t_brute,
            "states/s",
            "NumPy brute force over one action",
        ),
        BenchRow(
            "transfer",
            "query latency, 1 state",
            1e6 * t_one / calls,
            1e6 * t_one_raw / calls,
            "us/query",
            "raw cKDTree.query of both alternatives",
            higher_is_better=False,
            note="what a learner asking one (x, a) at a time pays",
        ),
    ]


def _brute_force(
    source: SourceInstances, alternatives: tuple[StateAlternative, ...], xs: np.ndarray, k: int
) -> list[np.ndarray]:
    """The k nearest of action 0 for each alternative, by computing every distance."""
    scaled = source.task.scale(source.state[source.action == 0])
    found = []
    for x in get_spec(TARGET_TASK).scale(xs):
        for alt in alternatives:
            d = np.linalg.norm(scaled[:, alt.source_columns] - x[alt.target_columns], axis=1)
            found.append(np.argpartition(d, k)[:k])
    return found


def record(task_id: str, agent: str, episodes: int, seed: int, progress: bool = True) -> SourceInstances:
    """Run `agent` on `task_id` for `episodes` episodes and keep its instances."""
    hook = Collect()
    learner = make_agent(agent, get_spec(task_id), seed)
    trial = run_trial(make(task_id), learner, episodes, seed, [hook])
    for _ in tqdm(trial, total=episodes, desc=task_id, disable=not progress):
        pass
    return hook.instances(get_spec(task_id))


def _flat(seeds: list[list[float]] | list[list[int]], episodes: slice) -> list[float]:
    """Those episodes of every seed's series, seed after seed."""
    return [value for trial in seeds for value in trial[episodes]]


@dataclass
class _Runs:
    """Per-episode CPU seconds, steps and planner backups of the runs with and without transfer, seed
    after seed."""

    cpu: tuple[list[list[float]], ...] = field(default_factory=lambda: ([], [], []))
    steps: tuple[list[list[int]], ...] = field(default_factory=lambda: ([], [], []))
    backups: tuple[list[list[float]], ...] = field(default_factory=lambda: ([], [], []))
    """State-action backups of the planner per episode."""
    # Sides: 0 with the source (default options), 1 without, 2 with the source and `RELEVANCE`.

    def per_step(self, side: int, episodes: slice) -> tuple[float, Spread]:
        """CPU ms per step over those episodes of every seed (totals' ratio), and its spread by episode."""
        cpu, steps = _flat(self.cpu[side], episodes), _flat(self.steps[side], episodes)
        rates = [1e3 * c / n for c, n in zip(cpu, steps, strict=True)]
        return 1e3 * sum(cpu) / sum(steps), Spread.of(rates, total=sum(cpu))

    def backups_per_step(self, side: int, episodes: slice) -> float:
        """The planner's state-action backups per step over those episodes of every seed."""
        return sum(_flat(self.backups[side], episodes)) / sum(_flat(self.steps[side], episodes))

    def trial_ratios(self, episodes: slice, sides: tuple[int, int] = (0, 1)) -> list[float]:
        """Per seed: side `sides[0]`'s CPU per step over side `sides[1]`'s (transfer's over no transfer's)."""
        i, j = sides
        return [
            (sum(a[episodes]) / sum(na[episodes])) / (sum(b[episodes]) / sum(nb[episodes]))
            for a, b, na, nb in zip(self.cpu[i], self.cpu[j], self.steps[i], self.steps[j], strict=True)
        ]


def _interleaved_runs(
    source: InstanceSource, episodes: int, seed: int, runs: _Runs, progress: bool = True
) -> None:
    """One mc3d run with `source`, one without and one with `source` and the relevance guard, of
    `episodes` episodes each, episode by episode in turn: a shared machine that slows down for a while
    slows every run alike, not one of them."""
    spec = get_spec(TARGET_TASK)
    trials = [
        run_trial(make(TARGET_TASK), make_agent(FITTED_RMAX, spec, seed, opts, s), episodes, seed)
        for s, opts in ((source, None), (None, None), (source, RELEVANCE))
    ]
    for side in range(len(trials)):
        runs.cpu[side].append([])
        runs.steps[side].append([])
        runs.backups[side].append([])
    desc = f"{TARGET_TASK} seed {seed}, with and without transfer, in turn"
    for _ in tqdm(range(episodes), desc=desc, disable=not progress):
        for side, trial in enumerate(trials):
            start = time.process_time()
            result = next(trial)
            runs.cpu[side][-1].append(time.process_time() - start)
            runs.steps[side][-1].append(result.steps)
            runs.backups[side][-1].append(result.stats.get("backups", 0.0))


def per_step_rows(sizes: Sizes, seed: int, progress: bool = True) -> list[BenchRow]:
    """CPU ms per mc3d step with a recorded source vs without: the first episodes, and whole trials."""
    if not sizes.per_step:
        print("bench transfer: per-step rows skipped (--quick)", file=sys.stderr)
        return []
    runs = _Runs()
    episodes = max(sizes.target_episodes, sizes.trial_episodes)
    for s in range(seed, seed + sizes.seeds):
        source = record(SOURCE_TASK, FITTED_RMAX, sizes.source_episodes, s, progress)
        index: InstanceSource = SourceIndex(find_mapping(source.task, get_spec(TARGET_TASK)), source)
        _interleaved_runs(index, episodes, s, runs, progress)
    trials = f"{sizes.seeds} seeds" if sizes.seeds > 1 else f"seed {seed}"

    def row(what: str, part: slice, goal: str, note: str, sides: tuple[int, int] = (0, 1)) -> BenchRow:
        (ours, spread), (base, base_spread) = runs.per_step(sides[0], part), runs.per_step(sides[1], part)
        if sizes.seeds > 1:
            ratios = runs.trial_ratios(part, sides)
            note += f"; per-trial ratio median {np.median(ratios):.2f}x ({min(ratios):.2f}-{max(ratios):.2f})"
        against = "Fitted R-MAX without transfer" if sides[1] == 1 else "TIMBREL with the default guard"
        return BenchRow(
            "transfer", what, ours, base, "ms/step", against, False,
            f"{trials}, CPU; {note}; goal: cost <= {goal}", spread, base_spread,
        )  # fmt: skip

    n = sizes.target_episodes
    first = f"source {sizes.source_episodes} episodes; where the source is used most"
    rows = [row(f"mc3d transfer, first {n} episodes", slice(0, n), "1.3x (speed >= 0.77x)", first)]
    guarded = "the relevance guard (issue #37) against the default guard, which does not act on this source"
    rows.append(
        row(f"mc3d transfer, relevance guard, first {n} episodes", slice(0, n), "1.1x", guarded, (2, 0))
    )
    # Why: the planner's work. A source makes every (x, a) known from the start, so a change of value
    # travels through the whole grid, where without it much of the grid still sits at V_max.
    ours, base = runs.backups_per_step(0, slice(0, n)), runs.backups_per_step(1, slice(0, n))
    if ours > 0 and base > 0:  # a learner that plans
        per_backup = (rows[0].ours / ours) / (rows[0].baseline / base)
        rows.append(BenchRow(
            "transfer", f"mc3d transfer, first {n} episodes, backups", ours, base, "backups/step",
            "Fitted R-MAX without transfer", False,
            f"{trials}; the planner's state-action backups per step, the same runs; CPU per backup, "
            f"all of a step's counted, {per_backup:.2f}x no transfer's",
        ))  # fmt: skip
    if episodes > n:
        whole = "the same runs; what the paper's 'about 2x' compares"
        rows.append(
            row(f"mc3d transfer, {episodes}-episode trials", slice(0, None), "1.1x (speed >= 0.91x)", whole)
        )
    return rows


@register_bench("transfer")
def bench_transfer(cfg: BenchConfig) -> list[BenchRow]:
    sizes = QUICK if cfg.quick else FULL if cfg.full else Sizes()
    source = synthetic_source(sizes.tuples, sizes.cars, cfg.seed)
    return [
        *build_rows(source, sizes),
        *query_rows(source, sizes, cfg.seed),
        *per_step_rows(sizes, cfg.seed, cfg.progress),
    ]
