"""`timbrel evaluate`: run a finished `timbrel learn` run's greedy policy with learning off.

    timbrel evaluate runs/mc3d-s0 --episodes 10 --seed 0

runs the agent the run saved at its end (`RUN/agent.pkl`) on the run's task
(`RUN/task.json`) for N episodes, acting greedily on what it learnt and
learning nothing (`pipeline.experiments.evaluate`), and writes to the output
folder (default `RUN/evaluate-seed-S`, replaced) `episodes.parquet`, the
per-episode table every run writes (`experiments/table.py`), and
`evaluation.json`, the summary it prints in one line: mean return and
successes by the task's rule. The learners are imported only when the command runs, so that
`timbrel --help` stays light.
"""

from __future__ import annotations

import argparse
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.checks import check_count

if TYPE_CHECKING:
    from pipeline.experiments.evaluate import Evaluation

TABLE = "episodes.parquet"
EVALUATION = "evaluation.json"
"""The summary's file, what marks a folder as an evaluation's."""
PREFIX = "evaluate-seed-"
"""The default output folder is `RUN/evaluate-seed-S` (`timbrel learn --overwrite` removes them)."""
OURS = (TABLE, EVALUATION)
"""What an evaluation's folder holds: one holding anything else is not replaced."""


@dataclass
class EvaluateConfig:
    """One evaluation of a finished run."""

    run: Path
    """The run folder (`timbrel learn --out`)."""
    episodes: int = 10
    """Episodes to run with learning off."""
    seed: int = 0
    """Episode i starts from the task's `reset(seed=seed + i)`."""
    out: Path | None = None
    """Output folder (replaced if it holds an evaluation); None: `RUN/evaluate-seed-SEED`."""

    def __post_init__(self) -> None:
        self.run = Path(self.run)
        check_count("--episodes", self.episodes, 1)
        check_count("--seed", self.seed, 0)
        if self.out is None:
            self.out = self.run / f"{PREFIX}{self.seed}"
        self.out = Path(self.out)


def check_out(out: Path) -> None:
    """Refuse an output folder that is a file or holds anything but an evaluation."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: a file, not a folder: choose another --out")
    others = sorted(p.name for p in out.iterdir() if p.name not in OURS) if out.is_dir() else []
    if others:
        raise ValueError(
            f"{out}: holds other files than an evaluation ({others[0]}, ...): choose a new or empty --out"
        )


def main(cfg: EvaluateConfig) -> Evaluation:
    """Evaluate, then write the table and the summary into `cfg.out`; nothing is written if it fails."""
    from pipeline.experiments.evaluate import evaluate
    from pipeline.experiments.table import write_json, write_table

    assert cfg.out is not None
    check_out(cfg.out)
    done = evaluate(cfg.run, cfg.episodes, cfg.seed)
    if cfg.out.is_dir():
        shutil.rmtree(cfg.out)  # an earlier evaluation (check_out let nothing else through)
    cfg.out.mkdir(parents=True)
    write_table(done.columns, cfg.out / TABLE)
    write_json(done.summary(), cfg.out / EVALUATION)
    return done


def cmd_evaluate(args: argparse.Namespace) -> int:
    cfg = EvaluateConfig(run=args.run, episodes=args.episodes, seed=args.seed, out=args.out)
    done = main(cfg)
    print(done.line())
    print(f"wrote {cfg.out}/{TABLE} and {EVALUATION}")
    return 0
