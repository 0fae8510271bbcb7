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

The table is rewritten after every episode and the agent checkpointed every
`checkpoint_seconds`, so a killed run keeps its finished episodes and
`--resume` continues it (`run_folder.py`).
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
from tqdm import tqdm

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.commands import run_folder
from pipeline.commands.checks import check_count, check_seconds
from pipeline.commands.rerun_hook import check_rerun_path, rerun_hooks
from pipeline.core.instances import InstanceSource
from pipeline.core.loop import EpisodeResult, RunHook, run_episode
from pipeline.experiments.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

COLUMNS = run_folder.STATS
"""Agent statistics stored per episode (0 where the agent does not report them)."""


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
    """Output folder (created); one holding a run is refused unless `overwrite` or `resume`."""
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
    overwrite: bool = False
    """Replace a run already in `out`."""
    resume: bool = False
    """Continue the run in `out` from its last checkpoint (a finished one is read back, not rerun)."""
    checkpoint_seconds: float = 120.0
    """Pickle the agent and task at most this often, for `resume` (0: never; a resumed run restarts)."""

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
        check_count("--episodes", self.episodes, 1)
        check_count("--seed", self.seed, 0)
        check_seconds("--checkpoint-seconds", self.checkpoint_seconds)
        if self.overwrite and self.resume:
            raise ValueError("--overwrite replaces a run and --resume continues it: choose one")
        if self.resume and (self.record is not None or self.rerun is not None):
            raise ValueError(
                "--resume cannot continue a --record dataset or a --rerun recording; resume without them"
            )
        tasks.get_spec(self.task)  # a clear error for an unknown task


def main(cfg: LearnConfig, source: InstanceSource | None = None) -> list[EpisodeResult]:
    """Run the trial (or continue it, with `resume`), write the run folder, return the episode results."""
    run_folder.check_out(cfg.out, cfg.overwrite, cfg.resume)
    if cfg.resume:
        run_folder.check_same_run(cfg.out, asdict(cfg))
        finished = _finished(cfg)
        if finished is not None:
            return finished
    ckpt = _start(cfg, source)
    spec = tasks.get_spec(cfg.task)
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "task.json").write_text(spec.to_json())
    config = {"learn": asdict(cfg), "agent": ckpt.agent.params()}
    (cfg.out / "config.json").write_text(json.dumps(config, indent=2, default=str))  # paths as strings
    _run(cfg, ckpt)
    found = run_folder.results(ckpt.columns)
    plot_curve(found, cfg.out / "curve.png", f"{cfg.agent} on {cfg.task}, seed {cfg.seed}")
    (cfg.out / run_folder.CHECKPOINT).unlink(missing_ok=True)
    return found


def _finished(cfg: LearnConfig) -> list[EpisodeResult] | None:
    """With `resume`: the results of a run that already has all its episodes (and no checkpoint left)."""
    table = cfg.out / run_folder.TABLE
    if (cfg.out / run_folder.CHECKPOINT).exists() or not table.exists():
        return None
    columns = run_folder.read_table(table)
    n = len(columns["episode"])
    if n > cfg.episodes:
        raise ValueError(f"{table} holds {n} episodes, more than --episodes {cfg.episodes}")
    if n < cfg.episodes:
        return None
    print(f"{cfg.out}: already finished ({n} episodes); nothing to resume", file=sys.stderr)
    return run_folder.results(columns)


def _start(cfg: LearnConfig, source: InstanceSource | None) -> Checkpoint:
    """The checkpoint to continue from (with `resume`), or a fresh agent and task."""
    key = run_folder.fingerprint(asdict(cfg))
    ckpt = load_checkpoint(cfg.out / run_folder.CHECKPOINT, key, cfg.seed) if cfg.resume else None
    if ckpt is not None:
        return ckpt
    if cfg.resume and (cfg.out / run_folder.TABLE).exists():
        print(f"{cfg.out}: no usable checkpoint to resume from: starting the run over", file=sys.stderr)
    spec = tasks.get_spec(cfg.task)
    if source is None and cfg.source is not None:
        from pipeline.transfer import IndexConfig, index_dataset

        source = index_dataset(cfg.source, spec, cfg.mapping, IndexConfig(merge=cfg.merge))
    agent = make_agent(cfg.agent, spec, cfg.seed, cfg.options, source)
    return Checkpoint(
        key, cfg.seed, agent, tasks.make(cfg.task, seed=cfg.seed), run_folder.empty_columns(), 0.0
    )


def _run(cfg: LearnConfig, ckpt: Checkpoint) -> None:
    """Run the episodes the checkpoint has not, writing the table after each."""
    spec, agent, columns = tasks.get_spec(cfg.task), ckpt.agent, ckpt.columns
    done = len(columns["episode"])
    table = run_folder.TableHook(cfg.out / run_folder.TABLE, columns, cfg.checkpoint_seconds, lambda: None)
    table.checkpoint = lambda: _checkpoint(cfg, ckpt, table)
    bar = tqdm(
        total=cfg.episodes, initial=done, desc=f"{cfg.agent} {cfg.task}", unit="ep", disable=not cfg.progress
    )
    with bar, ExitStack() as stack:
        hooks: list[RunHook] = [table, *rerun_hooks(stack, cfg.rerun, spec, agent, cfg.agent, cfg.seed)]
        first = 0
        if cfg.record is not None:
            from pipeline.store import DatasetWriter, Recorder, RunInfo

            writer = stack.enter_context(
                DatasetWriter(cfg.record, RunInfo(spec, cfg.agent, agent.params(), cfg.seed))
            )
            hooks.append(Recorder(writer))
            first = writer.first_episode
        try:
            for i in range(done, cfg.episodes):
                result = run_episode(ckpt.env, agent, first + i, hooks, seed=cfg.seed if i == 0 else None)
                bar.set_postfix(steps=result.steps, goals=sum(columns["goal"]))
                bar.update()
        except KeyboardInterrupt as exc:
            raise type(exc)(
                f"interrupted: {table.path} keeps the {len(columns['episode'])} finished episodes; "
                "add --resume to the same command to continue from the last checkpoint"
            ) from None
    note = getattr(agent, "guard_note", lambda: None)()
    if note:
        print(f"timbrel: {note}", file=sys.stderr)


def _checkpoint(cfg: LearnConfig, ckpt: Checkpoint, table: run_folder.TableHook) -> None:
    failed = save_checkpoint(cfg.out / run_folder.CHECKPOINT, ckpt)
    if failed is not None:
        table.every = 0.0
        print(f"timbrel learn: agent cannot be checkpointed ({failed!r}); --resume restarts", file=sys.stderr)


def write_table(results: Sequence[EpisodeResult], path: Path) -> None:
    """The per-episode Parquet table of `results`."""
    columns = run_folder.empty_columns()
    for result in results:
        run_folder.append(columns, result)
    run_folder.write_table(columns, path)


def plot_curve(results: list[EpisodeResult], path: Path, title: str) -> None:
    """Steps per episode, and the fraction of (x, a) known, against the episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # episodes, never "1.2"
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
    check_count("--trials", trials, 1)
    if (cfg.out / "manifest.json").exists():
        raise ValueError(f"{cfg.out} holds a dataset (manifest.json): write the runs to another --out")
    if (cfg.out / "summary.json").exists() and not (cfg.overwrite or cfg.resume):
        raise ValueError(
            f"{cfg.out} already holds runs (summary.json): continue them with --resume, replace them with "
            "--overwrite, or choose another --out"
        )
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
