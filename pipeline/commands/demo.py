"""`timbrel demo`: record a source task, transfer to the target, compare, plot and replay.

    timbrel demo --out demo-out

1. records `mc2d-standard` with Fitted R-MAX (`source_episodes` episodes) into
   `OUT/source` (Parquet + MCAP);
2. learns `mc3d` for `target_episodes` episodes with and without TIMBREL, on
   the same seeds (`OUT/no-transfer/seed-K`, `OUT/timbrel/seed-K`);
3. prints a comparison table, saves `OUT/comparison.png`, and writes the
   first transfer trial as a rerun recording, `OUT/timbrel.rrd`, when
   `rerun` is True.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.analysis import plots
from pipeline.commands import learn
from pipeline.commands.checks import check_count
from pipeline.commands.record import RecordConfig, record
from pipeline.core.loop import EpisodeResult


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
    target_episodes: int = 30
    """Target episodes per trial (the paper: 1000; a demo must be short)."""
    seeds: tuple[int, ...] = (0, 1)
    """Target trials, with and without transfer on each seed (the paper: 12)."""
    rerun: bool = True
    """Write `OUT/timbrel.rrd` for the first transfer trial."""
    progress: bool = True
    """Progress bars."""
    options: dict[str, Any] = field(default_factory=dict)
    """Fitted R-MAX config fields of the target learner (both conditions), e.g. a coarser grid."""

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.source_episodes < 1 or self.target_episodes < 1 or not self.seeds:
            raise ValueError("the demo needs at least one source episode, one target episode and one seed")
        for seed in self.seeds:
            check_count("--seed", seed, 0)


@dataclass(frozen=True)
class Row:
    """One line of the comparison table."""

    condition: str
    mean_steps: float
    first10: float
    first_goal: float
    goals: int
    ms_per_step: float


def _row(condition: str, trials: list[list[EpisodeResult]]) -> Row:
    steps = np.array([[r.steps for r in t] for t in trials], dtype=float)
    firsts = [next((r.episode + 1 for r in t if r.goal), np.inf) for t in trials]
    seconds = sum(r.seconds for t in trials for r in t)
    return Row(
        condition=condition,
        mean_steps=float(steps.mean()),
        first10=float(steps[:, :10].mean()),
        first_goal=float(np.median(firsts)),
        goals=int(sum(r.goal for t in trials for r in t)),
        ms_per_step=1000.0 * seconds / float(steps.sum()),
    )


def format_rows(rows: list[Row], episodes: int, trials: int) -> str:
    lines = [
        f"{'condition':<14} {'steps/episode':>14} {'episodes 1-10':>14} {'median 1st goal':>16} "
        f"{'goals':>6} {'ms/step':>8}",
    ]
    for r in rows:
        first = "never" if np.isinf(r.first_goal) else f"{r.first_goal:g}"
        lines.append(
            f"{r.condition:<14} {r.mean_steps:>14.1f} {r.first10:>14.1f} {first:>16} "
            f"{r.goals:>6} {r.ms_per_step:>8.2f}"
        )
    lines.append(f"({trials} trials x {episodes} episodes each; fewer steps per episode is better)")
    return "\n".join(lines)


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
    print(f"    {m.transitions} transitions, {m.goals} of {m.episodes} episodes reached the goal")
    runs: dict[str, list[list[EpisodeResult]]] = {"no transfer": [], "TIMBREL": []}
    for condition, folder, src in (("no transfer", "no-transfer", None), ("TIMBREL", "timbrel", source)):
        print(f"2/3 learning {cfg.target_task} {condition}, seeds {', '.join(map(str, cfg.seeds))}")
        for seed in cfg.seeds:
            rrd = cfg.out / "timbrel.rrd" if cfg.rerun and src is not None and seed == cfg.seeds[0] else None
            run = learn.LearnConfig(
                task=cfg.target_task,
                episodes=cfg.target_episodes,
                seed=seed,
                out=cfg.out / folder / f"seed-{seed}",
                progress=cfg.progress,
                source=src,
                rerun=rrd,
                options=dict(cfg.options),
                overwrite=True,
            )
            runs[condition].append(learn.main(run))
    rows = [_row(name, trials) for name, trials in runs.items()]
    print("3/3 comparison on " + cfg.target_task)
    print(format_rows(rows, cfg.target_episodes, len(cfg.seeds)))
    curves = {name: np.array([[r.steps for r in t] for t in trials]) for name, trials in runs.items()}
    window = max(1, min(10, cfg.target_episodes // 5))
    plot = plots.plot_curves(
        curves,
        cfg.out / "comparison.png",
        f"{cfg.target_task}: TIMBREL from {cfg.source_episodes} {cfg.source_task} episodes vs no transfer",
        window=window,
    )
    print(f"wrote {plot}" + (f" and {cfg.out / 'timbrel.rrd'} (timbrel replay it)" if cfg.rerun else ""))
    return rows
