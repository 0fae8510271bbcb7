"""`timbrel demo`: record a source task, transfer to the target, compare, plot and replay.

    timbrel demo --out demo-out

1. records `mc2d-standard` with Fitted R-MAX (`source_episodes` episodes) into
   `OUT/source` (Parquet + MCAP);
2. learns `mc3d` for `target_episodes` episodes with and without TIMBREL, on
   the same seeds, in two processes side by side (`OUT/no-transfer/seed-K`,
   `OUT/timbrel/seed-K`, each a `timbrel learn` run folder);
3. prints a comparison table, saves `OUT/comparison.png`, and writes the
   first transfer trial as a rerun recording, `OUT/timbrel.rrd`, when
   `rerun` is True.

The target learner uses the `original` preset (the original C++ code's
defaults), the setting where transfer pays: TIMBREL reaches the goal in the
first episode, while the learner without transfer reaches it in none of the
first 20. At the paper's printed parameters (the `paper` preset) the gain is
small; docs/reproduction.md has both.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from tqdm import tqdm

from pipeline import tasks
from pipeline.analysis import plots
from pipeline.analysis.measure import STEPS, Measure, measure_for
from pipeline.checks import check_count
from pipeline.commands import learn
from pipeline.commands.record import RecordConfig, record
from pipeline.core.loop import EpisodeResult

PAPER_NOTE = (
    "At the paper's printed parameters (--set preset=paper) the gain is small and not significant: "
    "see docs/reproduction.md"
)
"""The one line the demo ends with: the setting it shows is where transfer pays most."""


@dataclass
class DemoConfig:
    out: Path = field(default_factory=lambda: Path("demo-out"))
    """Output folder (source dataset, run folders, plot, recording); overwritten."""
    source_task: str = "mc2d-standard"
    """Source task, recorded with Fitted R-MAX."""
    target_task: str = "mc3d"
    """Target task."""
    source_episodes: int = 100
    """Episodes recorded in the source task (the paper: 100)."""
    target_episodes: int = 20
    """Target episodes per trial (the paper: 1000; 20 show the gap and keep the demo short)."""
    seeds: tuple[int, ...] = (0,)
    """Target trials, with and without transfer on each seed (the paper: 12)."""
    workers: int = 2
    """Processes running the target trials side by side (1: one after the other, in this process)."""
    rerun: bool = True
    """Write `OUT/timbrel.rrd` for the first transfer trial."""
    progress: bool = True
    """Progress bars."""
    options: dict[str, Any] = field(default_factory=dict)
    """Fitted R-MAX config fields of the target learner (both conditions), over the `original` preset."""

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.source_episodes < 1 or self.target_episodes < 1 or not self.seeds:
            raise ValueError("the demo needs at least one source episode, one target episode and one seed")
        for seed in self.seeds:
            check_count("--seed", seed, 0)
        check_count("workers", self.workers, 1)


@dataclass(frozen=True)
class Row:
    """One line of the comparison table, in the target task's measure (steps, or return)."""

    condition: str
    mean: float
    """The measure per episode, over every episode of every trial."""
    first10: float
    """The same over episodes 1-10."""
    first_success: float
    """Median first successful episode over the trials (inf: never)."""
    successes: int
    """Successful episodes, all trials."""
    ms_per_step: float


def _row(condition: str, trials: list[list[EpisodeResult]], measure: Measure = STEPS) -> Row:
    steps = np.array([[r.steps for r in t] for t in trials], dtype=float)
    values = steps if measure.column == "steps" else np.array([[r.ret for r in t] for t in trials])
    firsts = [next((r.episode + 1 for r in t if r.success), np.inf) for t in trials]
    seconds = sum(r.seconds for t in trials for r in t)
    return Row(
        condition=condition,
        mean=float(values.mean()),
        first10=float(values[:, :10].mean()),
        first_success=float(np.median(firsts)),
        successes=int(sum(r.success for t in trials for r in t)),
        ms_per_step=1000.0 * seconds / float(steps.sum()),
    )


def format_rows(rows: list[Row], episodes: int, trials: int, measure: Measure = STEPS) -> str:
    """The comparison table; its words are the measure's (`steps/episode`, `goals`; `return/episode`...)."""
    words = ("median 1st goal", "goals") if measure.goal else ("median 1st success", "successes")
    wf, wc = max(16, len(words[0])), max(6, len(words[1]))
    lines = [
        f"{'condition':<14} {measure.name + '/episode':>14} {'episodes 1-10':>14} {words[0]:>{wf}} "
        f"{words[1]:>{wc}} {'ms/step':>8}",
    ]
    for r in rows:
        first = "never" if np.isinf(r.first_success) else f"{r.first_success:g}"
        lines.append(
            f"{r.condition:<14} {r.mean:>14.1f} {r.first10:>14.1f} {first:>{wf}} "
            f"{r.successes:>{wc}} {r.ms_per_step:>8.2f}"
        )
    each = f"{trials} trial{'s' if trials != 1 else ''} x {episodes} episodes each"
    better = "fewer steps" if measure.lower_is_better else f"a higher {measure.name}"
    lines.append(f"({each}; {better} per episode is better)")
    return "\n".join(lines)


CONDITIONS = (("no transfer", "no-transfer"), ("TIMBREL", "timbrel"))
"""The two conditions: their names in the table and plot, and their folders under `out`."""


def _runs(cfg: DemoConfig, source: Path) -> list[tuple[str, learn.LearnConfig]]:
    """The `timbrel learn` runs, (condition, config), the two conditions of each seed side by side."""
    options = {"preset": "original", **cfg.options}
    runs = []
    for seed in cfg.seeds:
        for condition, folder in CONDITIONS:
            transfer = condition == "TIMBREL"
            run = learn.LearnConfig(
                task=cfg.target_task,
                episodes=cfg.target_episodes,
                seed=seed,
                out=cfg.out / folder / f"seed-{seed}",
                progress=False,
                source=source if transfer else None,
                rerun=cfg.out / "timbrel.rrd" if cfg.rerun and transfer and seed == cfg.seeds[0] else None,
                options=dict(options),
                overwrite=True,
            )
            runs.append((condition, run))
    return runs


def _finished_episodes(run: learn.LearnConfig) -> int:
    """Episodes in a run's table so far (it is rewritten atomically after every episode)."""
    try:
        return int(pq.read_metadata(run.out / learn.TABLE).num_rows)
    except (OSError, ValueError):  # not written yet
        return 0


def _learn_all(cfg: DemoConfig, runs: list[learn.LearnConfig]) -> list[list[EpisodeResult]]:
    """Run every `timbrel learn` run on `cfg.workers` processes; one progress bar over their episodes."""
    bar = tqdm(total=sum(r.episodes for r in runs), unit="ep", desc="episodes", disable=not cfg.progress)
    if cfg.workers == 1:
        found = []
        for run in runs:
            found.append(learn.main(run))
            bar.update(len(found[-1]))
        bar.close()
        return found
    # Spawned, as the experiment backends' workers: no inherited threads or numba state.
    context = multiprocessing.get_context("spawn")
    with bar, ProcessPoolExecutor(cfg.workers, mp_context=context) as pool:
        futures: list[Future[list[EpisodeResult]]] = [pool.submit(learn.main, run) for run in runs]
        try:
            pending = set(futures)
            while pending:
                _, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                bar.update(sum(_finished_episodes(r) for r in runs) - bar.n)
            return [f.result() for f in futures]
        finally:  # a failed run or Ctrl-C: start no queued one
            pool.shutdown(wait=True, cancel_futures=True)


def main(cfg: DemoConfig) -> list[Row]:
    """Run the whole demo; print and return the comparison."""
    source = cfg.out / "source"
    print(f"1/3 recording {cfg.source_episodes} episodes of {cfg.source_task} with Fitted R-MAX -> {source}")
    m = record(
        RecordConfig(
            out=source,
            task=cfg.source_task,
            agent="fitted-rmax",
            episodes=cfg.source_episodes,
            mode="overwrite",
            progress=cfg.progress,
        )
    )
    won = "reached the goal" if measure_for(tasks.resolve(cfg.source_task)).goal else "succeeded"
    print(f"    {m.transitions} transitions, {m.goals} of {m.episodes} episodes {won}")
    runs = _runs(cfg, source)
    processes = min(cfg.workers, len(runs))
    print(
        f"2/3 learning {cfg.target_task} (`original` preset) without transfer and with TIMBREL, "
        f"seed{'s' if len(cfg.seeds) > 1 else ''} {', '.join(map(str, cfg.seeds))}, "
        f"{processes} process{'es' if processes > 1 else ''}"
    )
    started = time.monotonic()
    found = _learn_all(cfg, [run for _, run in runs])
    trials: dict[str, list[list[EpisodeResult]]] = {condition: [] for condition, _ in CONDITIONS}
    for (condition, _), results in zip(runs, found, strict=True):
        trials[condition].append(results)
    measure = measure_for(tasks.resolve(cfg.target_task))
    rows = [_row(name, t, measure) for name, t in trials.items()]
    print(f"3/3 comparison on {cfg.target_task} ({time.monotonic() - started:.0f} s of learning)")
    print(format_rows(rows, cfg.target_episodes, len(cfg.seeds), measure))
    curves = {
        name: np.array([[r.steps if measure.column == "steps" else r.ret for r in t] for t in ts])
        for name, ts in trials.items()
    }
    window = max(1, min(10, cfg.target_episodes // 10))
    plot = plots.plot_curves(
        curves,
        cfg.out / "comparison.png",
        f"{cfg.target_task}, original preset: TIMBREL from {cfg.source_episodes} {cfg.source_task} "
        "episodes vs no transfer",
        window=window,
        measure=measure,
    )
    print(f"wrote {plot}" + (f" and {cfg.out / 'timbrel.rrd'} (timbrel replay it)" if cfg.rerun else ""))
    print(PAPER_NOTE)
    return rows
