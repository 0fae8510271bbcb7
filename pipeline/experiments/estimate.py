"""Before an experiment runs: the trials it will run, and an estimate of their CPU time.

How the estimate is made (`estimate`): in a scratch folder, on one seed (the
lowest of the trials to run), every condition with trials to run first runs
one episode from a one-episode source, untimed (a warm-up: the first run in
a process compiles or loads the agents' numba kernels, which each worker
does once, not each trial); then it runs its first K episodes, after its
source (if it has a recipe) is recorded for its first K episodes. The CPU
time of each (`time.process_time` of this process) is scaled up to a whole
trial by the episodes' wall times: the set-up (agent,
source index) and the first episode once, every later episode at the mean of
episodes 2..K. A source is counted once per seed, and not at all where it is
already recorded. A condition with finished trials (a resumed run) is not
timed: a trial of it is taken to cost their mean wall time, source included. The scratch folder is deleted.

For a learner that improves, this is an upper bound, often a loose one: its
first episodes are its longest and costliest. Fitted R-MAX on mc3d at the
paper's parameters (Figure 4a's no transfer, trial 0) spent 1.4 s on each of
episodes 2-3 but 0.11 s per episode over its 1000, so the estimate of such a
trial is about 13 times its cost; a learner that stays slow is estimated
closely (Sarsa on mc3d: 9 s a trial, against 11-15 s per 1000 episodes in
Figure 3's trials).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

from pipeline.experiments.paper import Experiment
from pipeline.experiments.trials import (
    Condition,
    SourceRecipe,
    TrialJob,
    record_source,
    run_trial_job,
    source_path,
)

Stage = Callable[[Condition, Path], Condition]
"""How a condition is run in the scratch folder (e.g. its mapping file copied there); default: as it is."""
T = TypeVar("T")


@dataclass(frozen=True)
class Timing:
    """One timed run: its CPU and wall seconds, and each episode's wall seconds."""

    cpu: float
    wall: float
    episodes: tuple[float, ...]

    def extrapolate(self, n: int) -> float:
        """CPU seconds of the same run for `n` episodes: set-up and episode 1 once, later episodes at the
        mean of episodes 2..K (K = 1: at episode 1's)."""
        k = len(self.episodes)
        setup = max(0.0, self.wall - sum(self.episodes))
        if k == 0:
            return self.cpu
        if n <= k:
            wall = setup + sum(self.episodes[:n])
        else:
            later = self.episodes[1:] or self.episodes
            wall = setup + self.episodes[0] + (n - 1) * sum(later) / len(later)
        return wall * (self.cpu / self.wall if self.wall > 0 else 1.0)


@dataclass(frozen=True)
class Estimate:
    """CPU seconds of an experiment's trials still to run, from a timing run."""

    episodes: int
    """Episodes timed per condition and per source (K)."""
    seed: int
    """Seed of the timing run."""
    trial_cpu: dict[str, float]
    """Per condition label: a trial's CPU seconds, its own source left out."""
    source_cpu: dict[str, float]
    """Per source recipe slug: recording one source's CPU seconds."""
    total_cpu: float
    """Every trial to run, with the sources they still need."""
    longest_cpu: float
    """The longest single trial (with its source): no number of workers finishes sooner."""
    seconds: float
    """Wall seconds the timing run took."""
    measured: frozenset[str] = frozenset()
    """Labels of the conditions estimated from their finished trials' wall times, not timed."""


def _timed(run: Callable[[], T]) -> tuple[T, float, float]:
    cpu, wall = time.process_time(), time.perf_counter()
    result = run()
    return result, time.process_time() - cpu, time.perf_counter() - wall


def _short(condition: Condition, episodes: int) -> Condition:
    source = condition.source
    if source is not None:
        source = replace(source, episodes=min(episodes, source.episodes))
    return replace(condition, episodes=min(episodes, condition.episodes), source=source)


def _time_source(recipe: SourceRecipe, seed: int, folder: Path) -> Timing:
    seconds, cpu, wall = _timed(lambda: record_source(recipe, seed, source_path(folder, recipe, seed)))
    return Timing(cpu, wall, tuple(seconds))


def _time_trial(job: TrialJob) -> Timing:
    outcome, cpu, wall = _timed(lambda: run_trial_job(job))
    return Timing(cpu, wall, tuple(outcome.columns["seconds"]))


def finished_seconds(done: Sequence[TrialJob]) -> dict[str, float]:
    """Per condition label: the mean wall seconds of its finished trials (their done markers)."""
    walls: dict[str, list[float]] = {}
    for job in done:
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            marker = json.loads(job.path(".json").read_text())
            walls.setdefault(job.condition.label, []).append(float(marker["wall_seconds"]))
    return {label: sum(w) / len(w) for label, w in walls.items()}


def estimate(
    todo: Sequence[TrialJob], episodes: int = 3, stage: Stage | None = None, done: Sequence[TrialJob] = ()
) -> Estimate:
    """Time the first `episodes` episodes of each condition of `todo` (and of its source) on one seed,
    in a scratch folder, and scale them to the trials `todo` holds (the module's docstring says how). A
    condition with finished trials in `done` is not timed: a trial of it costs their mean wall time."""
    if not todo:
        raise ValueError("nothing to estimate: every trial is finished")
    if episodes < 1:
        raise ValueError(f"timing episodes must be >= 1, got {episodes}")
    seed = min(job.seed for job in todo)
    measured = finished_seconds(done)
    timed = [
        c for c in {job.condition.label: job.condition for job in todo}.values() if c.label not in measured
    ]
    runs: dict[str, Timing] = {}
    sources: dict[str, Timing] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="timbrel-timing-") as tmp:
        scratch = Path(tmp)
        for condition in timed:  # the warm-up: compiles (or loads) the kernels, not counted
            warm = _short((stage or (lambda c, _: c))(condition, scratch), 1)
            run_trial_job(TrialJob(warm, 0, seed, scratch / "warm-up" / warm.slug, scratch / "warm-up"))
        for condition in timed:
            short = _short((stage or (lambda c, _: c))(condition, scratch), episodes)
            full = condition.source
            if short.source is not None and full is not None and full.slug not in sources:
                sources[full.slug] = _time_source(short.source, seed, scratch / "sources")
            job = TrialJob(short, 0, seed, scratch / short.slug, scratch / "sources", checkpoint_seconds=0)
            runs[condition.label] = _time_trial(job)
    trial_cpu = {**measured, **{c.label: runs[c.label].extrapolate(c.episodes) for c in timed}}
    source_cpu = {c.source.slug: sources[c.source.slug].extrapolate(c.source.episodes)
                  for c in timed if c.source is not None}  # fmt: skip
    total, longest, counted = 0.0, 0.0, set()
    for job in todo:
        cpu = trial_cpu[job.condition.label]
        recipe = job.condition.source
        if recipe is not None and recipe.slug in source_cpu and (recipe.slug, job.seed) not in counted:
            counted.add((recipe.slug, job.seed))
            if not (source_path(job.sources, recipe, job.seed) / ".complete").exists():
                cpu += source_cpu[recipe.slug]
        total, longest = total + cpu, max(longest, cpu)
    seconds = time.perf_counter() - started
    return Estimate(episodes, seed, trial_cpu, source_cpu, total, longest, seconds, frozenset(measured))


def duration(seconds: float) -> str:
    """`12.3 s`, `14 min`, `3.4 h`."""
    if seconds < 90:
        return f"{seconds:.1f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _seeds(seeds: Sequence[int]) -> str:
    """`0-11`, or `0, 3, 5` where they are not a run of consecutive seeds."""
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def plan_lines(
    exp: Experiment,
    conditions: Sequence[Condition],
    todo: Sequence[TrialJob],
    done: Sequence[TrialJob],
    found: Estimate | None = None,
) -> list[str]:
    """What `todo` will run, condition by condition (with the estimate's CPU per trial, if any)."""
    lines = []
    for c in conditions:
        mine = [j for j in todo if j.condition.label == c.label]
        finished = sum(j.condition.label == c.label for j in done)
        what = f"{c.agent} on {c.task}, {c.episodes} episodes"
        if c.source is not None:
            what += f", source {c.source.episodes} {c.source.agent} episodes on {c.source.task}"
        runs = f"{len(mine)} to run (seeds {_seeds([j.seed for j in mine])})" if mine else "none to run"
        line = f"  {c.label} ({what}): {runs}, {finished} finished"
        if found is not None and mine:
            line += f"; ~{duration(found.trial_cpu[c.label])} CPU a trial"
            if c.label in found.measured:
                line += " (the mean of its finished trials)"
            elif c.source is not None:
                line += f" + ~{duration(found.source_cpu[c.source.slug])} a source"
        lines.append(line)
    return lines


def estimate_lines(found: Estimate, trials: int, workers: int) -> list[str]:
    """The estimate's totals, and how it was made."""
    parallel = max(1, min(workers, os.cpu_count() or 1, trials))
    wall = max(found.total_cpu / parallel, found.longest_cpu)
    later = f"2-{found.episodes}" if found.episodes > 2 else ("2" if found.episodes == 2 else "1")
    total = (
        f"estimate: ~{duration(found.total_cpu)} of CPU for {trials} trial(s), about {duration(wall)} "
        f"with {workers} worker(s) on {os.cpu_count() or 1} core(s)"
    )
    if found.measured >= found.trial_cpu.keys():
        return [total, "  (from the mean wall time of each condition's finished trials)"]
    return [
        total,
        f"  (from a timing run of the first {found.episodes} episode(s) of each condition and of its source "
        f"on seed {found.seed}, after a one-episode warm-up, which took {duration(found.seconds)}: a trial's "
        f"CPU time is the timing run's with later episodes at the mean of episode(s) {later}; a learner's "
        f"first episodes are its costliest, so for one that learns this is an upper bound, often a loose "
        f"one: about 13x for Fitted R-MAX on mc3d)",
    ]
