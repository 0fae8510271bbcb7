"""`timbrel experiment NAME`: run the paper's figures as resumable sets of trials, then report.

Output, per experiment, under `out/NAME/`: a folder per condition with every
trial's per-episode table (`trial-k.parquet`, done marker `trial-k.json`),
`curves.png`, `ttests.csv`, `success.csv`, `wall_time.csv` and `report.md`.
Recorded source datasets go to `out/sources/`, shared by the experiments.
Rerunning the same command resumes: finished trials are skipped, a trial that
was running continues from its last checkpoint (or from its start). A trial
another experiment in the same results folder already finished (same
condition but for its label, same seed) is copied, not run again
(`reuse.py`): Figure 3's Fitted R-MAX is the "No transfer" of 4a, 5a and 5b.

`timbrel experiment transfer --source S --target T` builds its experiment
from the command line (`experiments/pair.py`), prints its plan with an
estimate of its CPU time (`experiments/estimate.py`) and runs it like the
figures; `--dry-run` prints any experiment's plan and estimate, writing nothing.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.agents import AGENTS
from pipeline.analysis import ANALYSES
from pipeline.checks import check_count, check_seconds
from pipeline.experiments.backends import BackendConfig, Progress, run_jobs
from pipeline.experiments.estimate import Stage, estimate, estimate_lines, plan_lines
from pipeline.experiments.pair import PairConfig, prepare, timing_stage
from pipeline.experiments.paper import Experiment
from pipeline.experiments.registry import resolve
from pipeline.experiments.reuse import find_twin, reuse_twin
from pipeline.experiments.trials import Condition, TrialJob, TrialOutcome, done_marker, finish


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run and where; None falls back to the experiment's own (the paper's) values."""

    name: str = "all"
    """An experiment of `registry.EXPERIMENTS` (fig3, fig4a, fig5a, fig5b, sensitivity), or `all`
    (`transfer` runs through `run_transfer`)."""
    trials: int | None = None
    """Trials per condition; None: the experiment's (the paper: 12)."""
    episodes: int | None = None
    """Episodes per trial for every condition; None: each condition's (the paper's)."""
    out: Path = Path("datasets/results")
    """Results folder; each experiment writes to `out/NAME/`."""
    seed: int = 0
    """Trial k of every condition uses seed `seed + k`."""
    backend: BackendConfig = field(default_factory=BackendConfig)
    """Where the trials run."""
    flush_seconds: float = 2.0
    """A running trial rewrites its partial table at most this often."""
    only: tuple[str, ...] = ()
    """Run only these conditions (labels or folder names); empty: all. The report still shows every one."""
    checkpoint_seconds: float = 120.0
    """A running trial pickles its agent and task at most this often, to resume after a kill (0: never)."""
    rmax_options: dict[str, Any] = field(default_factory=dict)
    """Fitted R-MAX config fields overriding those of every target Fitted R-MAX condition (not sources)."""
    index_options: dict[str, Any] = field(default_factory=dict)
    """Source index settings (`IndexConfig` fields, e.g. `merge`) overriding those of every transfer
    condition."""
    progress: bool = True
    """Show the progress bar."""
    timing_episodes: int = 0
    """Before running, time this many episodes of each condition and print the plan with an estimate of
    its CPU time (`experiments/estimate.py`); 0: no timing run."""
    dry_run: bool = False
    """Print the plan (and the estimate, with `timing_episodes`) and stop: nothing is written."""
    task: str | None = None
    """`sensitivity` only: the task whose settings to map (`sensitivity.sensitivity_for`); None: mc3d."""

    def __post_init__(self) -> None:
        check_count("--trials", self.trials, 1, optional=True)
        check_count("--episodes", self.episodes, 1, optional=True)
        check_count("--seed", self.seed, 0)
        check_seconds("--checkpoint-seconds", self.checkpoint_seconds)
        check_seconds("flush_seconds", self.flush_seconds)
        check_count("--timing-episodes", self.timing_episodes, 0)


def _conditions(exp: Experiment, cfg: ExperimentConfig) -> tuple[Condition, ...]:
    conditions = tuple(
        dataclasses.replace(c, options={**c.options, **cfg.rmax_options}) if c.agent == "fitted-rmax" else c
        for c in exp.conditions
    )
    conditions = tuple(
        dataclasses.replace(c, index={**c.index, **cfg.index_options}) if c.transfers else c
        for c in conditions
    )
    if cfg.episodes is None:
        return conditions
    if cfg.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {cfg.episodes}")
    return tuple(dataclasses.replace(c, episodes=cfg.episodes) for c in conditions)


def check_available(exp: Experiment, conditions: tuple[Condition, ...]) -> None:
    """Fail before running anything if a condition names an agent that is not registered."""
    names = {*(c.agent for c in conditions), *(c.source.agent for c in conditions if c.source)}
    missing = sorted(n for n in names if n not in AGENTS)
    if missing:
        raise ValueError(
            f"experiment {exp.name} needs agent {', '.join(map(repr, missing))}, which is not registered "
            f"(registered: {', '.join(sorted(AGENTS))})"
        )


def _selected(exp: Experiment, conditions: tuple[Condition, ...], only: tuple[str, ...]) -> list[Condition]:
    if not only:
        return list(conditions)
    wanted = {name.lower() for name in only}
    known = {c.slug for c in conditions} | {c.label.lower() for c in conditions}
    if wanted - known:
        raise ValueError(
            f"experiment {exp.name} has no condition {', '.join(sorted(wanted - known))}; "
            f"its conditions are {', '.join(c.slug for c in conditions)}"
        )
    return [c for c in conditions if c.slug in wanted or c.label.lower() in wanted]


def plan(
    exp: Experiment, cfg: ExperimentConfig
) -> tuple[tuple[Condition, ...], list[TrialJob], list[TrialJob]]:
    """All the conditions, and the jobs of the selected ones still to run and finished (a dry run only
    counts a finished twin elsewhere as finished; it copies nothing)."""
    conditions = _conditions(exp, cfg)
    trials = exp.trials if cfg.trials is None else cfg.trials
    if trials < 1:
        raise ValueError(f"--trials must be >= 1, got {trials}")
    folder = cfg.out.resolve() / exp.name  # absolute: Ray workers may run elsewhere
    todo: list[TrialJob] = []
    done: list[TrialJob] = []
    reused = 0
    for c in _selected(exp, conditions, cfg.only):
        for k in range(trials):
            job = TrialJob(
                c,
                k,
                cfg.seed + k,
                folder / c.slug,
                cfg.out.resolve() / "sources",
                cfg.flush_seconds,
                cfg.checkpoint_seconds,
            )
            finished = done_marker(job) is not None
            if not finished and (find_twin(job) is not None if cfg.dry_run else reuse_twin(job)):
                finished, reused = True, reused + 1
            (done if finished else todo).append(job)
    if reused:
        verb = "would reuse" if cfg.dry_run else "reused"
        print(f"{exp.name}: {verb} {reused} finished trial(s) of the same condition and seed from {cfg.out}")
    return conditions, todo, done


def _finish(job: TrialJob, outcome: TrialOutcome) -> None:
    finish(job, outcome)


def preview(
    exp: Experiment,
    cfg: ExperimentConfig,
    conditions: tuple[Condition, ...],
    todo: list[TrialJob],
    done: list[TrialJob],
    stage: Stage | None = None,
) -> None:
    """Print the trials to run, condition by condition, with the estimate of their CPU time if asked."""
    found = estimate(todo, cfg.timing_episodes, stage, done) if todo and cfg.timing_episodes else None
    print(f"{exp.name}: the plan in {cfg.out / exp.name}:")
    for line in plan_lines(exp, conditions, todo, done, found):
        print(line)
    if found is not None:
        for line in estimate_lines(found, len(todo), cfg.backend.workers):
            print(line)
    print(flush=True)


def dry_run(exp: Experiment, cfg: ExperimentConfig, stage: Stage | None = None) -> None:
    """Print the plan of `exp` (with the estimate, if `cfg.timing_episodes`) and write nothing."""
    conditions, todo, done = plan(exp, dataclasses.replace(cfg, dry_run=True))
    if todo:
        check_available(exp, tuple({j.condition.label: j.condition for j in todo}.values()))
    preview(exp, cfg, conditions, todo, done, stage)


def run_experiment(exp: Experiment, cfg: ExperimentConfig, stage: Stage | None = None) -> Path:
    """Run every unfinished trial of `exp`, then write its outputs; returns its report.md. With
    `cfg.timing_episodes`, print the plan and its estimate first (`stage`: how the timing run runs a
    condition)."""
    if cfg.dry_run:
        raise ValueError("a dry run runs nothing: call dry_run")
    conditions, todo, done = plan(exp, cfg)
    if todo:
        check_available(exp, tuple({j.condition.label: j.condition for j in todo}.values()))
    if cfg.timing_episodes:
        preview(exp, cfg, conditions, todo, done, stage)
    total = sum(j.condition.episodes for j in (*todo, *done))
    print(
        f"{exp.name}: {len(done)} of {len(todo) + len(done)} trials already finished in "
        f"{cfg.out / exp.name}; "
        f"running {len(todo)} on {cfg.backend.backend} with {cfg.backend.workers} worker(s)",
        flush=True,
    )
    progress = Progress(
        total, len(todo) + len(done), sum(j.condition.episodes for j in done), len(done), cfg.progress
    )
    try:
        run_jobs(todo, cfg.backend, progress, _finish)
    finally:
        progress.close()
    trials = exp.trials if cfg.trials is None else cfg.trials
    report = ANALYSES[exp.analysis](exp, cfg.out / exp.name, conditions, trials)
    print(
        f"{exp.name}: wrote {report.parent}/ (report.md, curves.png, ttests.csv, success.csv, wall_time.csv)"
    )
    return report


def run_transfer(pair: PairConfig, cfg: ExperimentConfig) -> Path | None:
    """`timbrel experiment transfer`: the pair's experiment, its plan and estimate printed, then run
    (a dry run stops after the plan and writes nothing); returns its report.md (None: a dry run)."""
    exp, choice = prepare(pair, cfg.out, write=not cfg.dry_run)
    kept = next((c.mapping for c in exp.conditions if c.mapping is not None), None)
    print(f"{exp.name}: {exp.title}; mapping: {choice.origin}" + (f", kept as {kept}" if kept else ""))
    if cfg.dry_run:
        dry_run(exp, cfg, timing_stage(choice))
        return None
    return run_experiment(exp, cfg, timing_stage(choice))


def main(cfg: ExperimentConfig) -> list[Path]:
    """Run the experiment(s) `cfg.name` names; returns their report.md paths (none for a dry run)."""
    if cfg.task is not None and cfg.name != "sensitivity":
        raise ValueError(f"--task applies to experiment sensitivity only, not {cfg.name}")
    if cfg.task is not None:
        from pipeline.experiments.sensitivity import sensitivity_for

        return [run_experiment(sensitivity_for(cfg.task), cfg)]
    if cfg.dry_run:
        for exp in resolve(cfg.name):
            dry_run(exp, cfg)
        return []
    return [run_experiment(exp, cfg) for exp in resolve(cfg.name)]
