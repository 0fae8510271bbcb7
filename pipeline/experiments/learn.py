"""`timbrel learn`: one trial of Fitted R-MAX on a task, with a per-episode table and a learning curve.

    timbrel learn --task mc3d --episodes 200 --seed 0 --out runs/mc3d-s0

writes to the output folder `episodes.parquet` (episode, steps, return,
goal, wall seconds, fraction of (x, a) known, planning backups and jumps, source
statistics, and with a source what the transfer guard did: `guard_*`),
`config.json` (this config and the agent's parameters), `task.json` (the
TaskSpec) and `curve.png`. With `--trials N` it runs seeds 0..N-1 into
`OUT/seed-K` and prints (and writes to `OUT/summary.json`) the figures the
paper reports: mean steps per episode over episodes 1-5, 1-10, 1-20 and the
last 20, transitions in the first 100 episodes, and the episode
of each trial's first goal.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.agents.instances import InstanceSource
from pipeline.experiments.rerun_hook import check_rerun_path, rerun_hooks
from pipeline.experiments.runner import EpisodeResult, RunHook, run_trial

COLUMNS = ("known_fraction", "backups", "planning_calls", "jumps", "source_rows", "source_instances")
"""Agent statistics stored per episode (0 where the agent does not report them)."""
GUARD_COLUMNS = ("guard_dropped", "guard_dropped_share", "guard_source_off", "guard_ties")
"""What the transfer guard did (`pipeline.agents.guard.GuardLog`), stored when the agent reports it."""


@dataclass
class LearnConfig:
    """One learning trial."""

    task: str = "mc3d"
    """Task id (see `timbrel tasks`)."""
    episodes: int = 200
    """Number of episodes."""
    seed: int = 0
    """Seed of the task's start perturbation and of the agent (Fitted R-MAX draws random numbers only in
    its transfer guard's `tie` part)."""
    out: Path = field(default_factory=lambda: Path("runs/learn"))
    """Output folder (created; existing files in it are overwritten)."""
    agent: str = "fitted-rmax"
    """Agent name in `pipeline.agents.AGENTS`."""
    options: dict[str, Any] = field(default_factory=dict)
    """Agent options: config field names and `preset` (e.g. {"preset": "original"})."""
    progress: bool = True
    """Show a tqdm progress bar."""
    record: Path | None = None
    """Also write every observed instance as a dataset there (`pipeline.store`); None: don't."""
    source: Path | None = None
    """TIMBREL: a source-task dataset whose translated instances fill in where own data fall short."""
    mapping: Path | None = None
    """Inter-task mapping file for `source`; None: the built-in one for the two tasks."""
    merge: str = "pairs"
    """How the source index interleaves the mapping's alternatives (`IndexConfig.merge`)."""
    rerun: Path | None = None
    """Also log the run to this rerun recording (`.rrd`, overwritten); None: rerun is never imported."""

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        self.record = None if self.record is None else Path(self.record)
        self.source = None if self.source is None else Path(self.source)
        self.mapping = None if self.mapping is None else Path(self.mapping)
        if self.mapping is not None and self.source is None:
            raise ValueError("a mapping file needs a source dataset (--source DIR)")
        from pipeline.transfer import IndexConfig

        IndexConfig(merge=self.merge)  # a clear error for an unknown merge
        self.rerun = check_rerun_path(self.rerun)
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        tasks.get_spec(self.task)  # a clear error for an unknown task


def main(cfg: LearnConfig, source: InstanceSource | None = None) -> list[EpisodeResult]:
    """Run the trial, write the run folder, and return the episode results."""
    spec = tasks.get_spec(cfg.task)
    if source is None and cfg.source is not None:
        from pipeline.transfer import IndexConfig, index_dataset

        source = index_dataset(cfg.source, spec, cfg.mapping, IndexConfig(merge=cfg.merge))
    agent = make_agent(cfg.agent, spec, cfg.seed, cfg.options, source)
    env = tasks.make(cfg.task, seed=cfg.seed)
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "task.json").write_text(spec.to_json())
    config = {"learn": asdict(cfg), "agent": agent.params()}
    (cfg.out / "config.json").write_text(json.dumps(config, indent=2, default=str))  # paths as strings
    results: list[EpisodeResult] = []
    goals = 0
    bar = tqdm(total=cfg.episodes, desc=f"{cfg.agent} {cfg.task}", unit="ep", disable=not cfg.progress)
    with bar, ExitStack() as stack:
        hooks: list[RunHook] = rerun_hooks(stack, cfg.rerun, spec, agent, cfg.agent, cfg.seed)
        first = 0
        if cfg.record is not None:
            from pipeline.store import DatasetWriter, Recorder, RunInfo

            writer = stack.enter_context(
                DatasetWriter(cfg.record, RunInfo(spec, cfg.agent, agent.params(), cfg.seed))
            )
            hooks.append(Recorder(writer))
            first = writer.first_episode
        for result in run_trial(env, agent, cfg.episodes, cfg.seed, hooks, first):
            results.append(result)
            goals += result.goal
            bar.set_postfix(steps=result.steps, goals=goals)
            bar.update()
    note = getattr(agent, "guard_note", lambda: None)()
    if note:
        print(f"timbrel: {note}", file=sys.stderr)
    write_table(results, cfg.out / "episodes.parquet")
    plot_curve(results, cfg.out / "curve.png", f"{cfg.agent} on {cfg.task}, seed {cfg.seed}")
    return results


def write_table(results: list[EpisodeResult], path: Path) -> None:
    """The per-episode Parquet table."""
    columns: dict[str, Any] = {
        "episode": pa.array([r.episode for r in results], pa.int32()),
        "steps": pa.array([r.steps for r in results], pa.int32()),
        "return": pa.array([r.ret for r in results], pa.float64()),
        "goal": pa.array([r.goal for r in results], pa.bool_()),
        "seconds": pa.array([r.seconds for r in results], pa.float64()),
    }
    for name in COLUMNS:
        columns[name] = pa.array([float(r.stats.get(name, 0.0)) for r in results], pa.float64())
    for name in GUARD_COLUMNS:
        if any(name in r.stats for r in results):
            columns[name] = pa.array([float(r.stats.get(name, 0.0)) for r in results], pa.float64())
    pq.write_table(pa.table(columns), path)


def plot_curve(results: list[EpisodeResult], path: Path, title: str) -> None:
    """Steps per episode, and the fraction of (x, a) known, against the episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    episodes = [r.episode + 1 for r in results]
    ax.plot(episodes, [r.steps for r in results], color="tab:blue", lw=1)
    ax.set_xlabel("episode")
    ax.set_ylabel("steps per episode", color="tab:blue")
    ax.set_ylim(0, 520)
    if all("known_fraction" in r.stats for r in results):
        known = [r.stats["known_fraction"] for r in results]
        twin = ax.twinx()
        twin.plot(episodes, known, color="tab:orange", lw=1)
        twin.set_ylabel("fraction of (x, a) known", color="tab:orange")
        twin.set_ylim(0, 1.02)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main_trials(cfg: LearnConfig, trials: int) -> dict[str, Any]:
    """Run seeds 0..trials-1 into `cfg.out / seed-K`; return and write the summary."""
    steps: list[list[int]] = []
    first: list[int] = []
    for seed in range(trials):
        record = None if cfg.record is None else cfg.record / f"seed-{seed}"
        rerun = None if cfg.rerun is None else cfg.rerun.with_name(f"{cfg.rerun.stem}-seed-{seed}.rrd")
        results = main(replace(cfg, seed=seed, out=cfg.out / f"seed-{seed}", record=record, rerun=rerun))
        steps.append([r.steps for r in results])
        first.append(next((r.episode + 1 for r in results if r.goal), 0))
    summary = summarize(steps, first)
    (cfg.out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def summarize(steps: Sequence[Sequence[int]], first: Sequence[int]) -> dict[str, Any]:
    """Steps per episode of each trial and its first-goal episode (0: never) -> the paper's figures."""
    S = np.array(steps, dtype=float)
    n = S.shape[1]
    out: dict[str, Any] = {"trials": len(first), "episodes": n}
    for k in (5, 10, 20):
        if n >= k:
            out[f"mean steps 1-{k}"] = round(float(S[:, :k].mean()), 1)
    if n >= 100:
        out["transitions in 100 episodes"] = round(float(S[:, :100].sum(axis=1).mean()))
        out["trials with a goal within 100 episodes"] = sum(0 < f <= 100 for f in first)
    last = S[:, -20:].mean(axis=1)
    out["mean steps, last 20 episodes"] = round(float(last.mean()), 1)
    out["best trial, last 20 episodes"] = round(float(last.min()), 1)
    out["first goal episode per trial (0: never)"] = list(first)
    out["median first goal episode (never = inf)"] = float(np.median([f or np.inf for f in first]))
    return out
