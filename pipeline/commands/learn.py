"""`timbrel learn`: one trial of Fitted R-MAX on a task, with a per-episode table and a learning curve.

    timbrel learn --task mc3d --episodes 200 --seed 0 --out runs/mc3d-s0

writes to the output folder `episodes.parquet` (episode, steps, return,
goal, wall seconds, then what the agent reports: fraction of (x, a) known,
planning backups and jumps, source statistics, and with a source what the
transfer guard did: `guard_*`; NaN where an episode reports nothing),
`config.json` (this config and the agent's parameters), `task.json` (the
TaskSpec), `curve.png` and, once the run is finished, `agent.pkl`: the agent as
the run left it, which `timbrel evaluate` runs greedily with learning off
(`experiments/saved_agent.py`). With `--trials N` it runs seeds 0..N-1 into
`OUT/seed-K` and prints (and writes to `OUT/summary.json`) the figures the
paper reports: mean steps per episode over episodes 1-5, 1-10, 1-20 and the
last 20, transitions in the first 100 episodes, and the episode
of each trial's first goal.

With `mapping="auto"` (`--mapping auto`) it learns alone for `mapping_episodes`
episodes, searches the mapping from them and transfers through the chosen one
from then on (`experiments/auto_mapping.py`); the folder also gets
`mapping-search.json` (the ranked table) and `mapping.toml` (the chosen
mapping).

The trial runs through the experiments' runner (`experiments/runner.py`):
the table is rewritten after every episode and the agent checkpointed
(`episodes.ckpt.pkl`) every `checkpoint_seconds`, so a killed run keeps its
finished episodes and `--resume` continues it. Everything is checked before
anything is written: a refused command leaves no file behind.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.checks import check_count, check_seconds
from pipeline.commands import evaluate
from pipeline.commands.rerun_hook import check_rerun_path, rerun_hooks
from pipeline.core import files
from pipeline.core.agent import Agent
from pipeline.core.instances import InstanceSource
from pipeline.core.loop import EpisodeResult, RunHook
from pipeline.experiments import runner
from pipeline.experiments.checkpoint import Checkpoint
from pipeline.experiments.saved_agent import AGENT, save_agent
from pipeline.experiments.settings import DEFAULT_MAPPING_EPISODES, SEARCH_FILES, is_auto
from pipeline.experiments.table import read_table, results

TABLE = "episodes.parquet"
CHECKPOINT = "episodes.ckpt.pkl"
RUN_FILES = (TABLE, CHECKPOINT, AGENT)
"""Files whose presence means the folder holds a run (one that never finished an episode loses nothing)."""
OURS = (*RUN_FILES, *SEARCH_FILES, "config.json", "task.json", "curve.png", "minari-source")
"""What a run folder may hold before its first episode (a run killed before its first episode leaves
config.json): a folder of other files holds no run."""
MINARI = "minari:"
"""`--source minari:NAME`: a Minari dataset, imported into `OUT/minari-source` when the run starts."""
FORMAT_1_CHECKPOINT = "checkpoint.pkl"
"""Where learn kept its checkpoint before the one runner: not read, but named when a resume ignores it."""
NOT_THE_RUN = ("out", "progress", "overwrite", "resume", "checkpoint_seconds", "episodes", "rerun", "record")
"""`LearnConfig` fields that do not change what the run computes (episodes: a run can be extended)."""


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
    source: Path | list[Path] | None = None
    """TIMBREL: a source-task dataset whose translated instances fill in where own data fall short;
    `minari:NAME` is a Minari dataset, imported into `out/minari-source` once the run is checked. A list:
    several datasets at once, each through its built-in mapping (`pipeline.transfer.SourceSet`; with
    `transfer_guard=relevance` each weighed by its own relevance)."""
    mapping: Path | str | None = None
    """Inter-task mapping file for `source`; None: the built-in one for the two tasks; the string `"auto"`:
    learn alone for `mapping_episodes` episodes, search the mapping from them, then transfer through the
    chosen one (`experiments/auto_mapping.py`; the folder keeps mapping-search.json and mapping.toml)."""
    mapping_episodes: int | None = None
    """With `mapping="auto"`: episodes learnt alone before the search (None: 1); they count as the run's
    first episodes."""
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
        if isinstance(self.source, (list, tuple)):
            many = [Path(p) for p in self.source]
            self.source = many[0] if len(many) == 1 else (many or None)
        elif self.source is not None:
            self.source = Path(self.source)
        if isinstance(self.source, list):
            if any(str(p).startswith(MINARI) for p in self.source):
                raise ValueError(
                    "--source minari:NAME works as the only --source; record it first for several"
                )
            if self.mapping is not None:
                raise ValueError(
                    "--mapping is for one --source; with several, each goes through its built-in mapping"
                )
        if self.mapping is not None and not is_auto(self.mapping):
            self.mapping = Path(self.mapping)
        if is_auto(self.mapping):
            self._check_auto()
        elif self.mapping_episodes is not None:
            raise ValueError("--mapping-episodes is for --mapping auto (episodes alone before its search)")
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

    def _check_auto(self) -> None:
        if self.source is None:
            raise ValueError("--mapping auto searches the mapping from a source dataset: add --source DIR")
        if self.mapping_episodes is None:
            self.mapping_episodes = DEFAULT_MAPPING_EPISODES
        check_count("--mapping-episodes", self.mapping_episodes, 1)
        if self.mapping_episodes >= self.episodes:
            raise ValueError(
                f"--mapping-episodes {self.mapping_episodes} leaves no episode of the {self.episodes} "
                "(--episodes) to transfer in: learn alone for fewer"
            )

    @property
    def minari(self) -> str | None:
        """The Minari dataset id of `source: minari:NAME`, else None."""
        text = "" if self.source is None or isinstance(self.source, list) else str(self.source)
        return text[len(MINARI) :] if text.startswith(MINARI) else None


def main(cfg: LearnConfig) -> list[EpisodeResult]:
    """Run the trial (or continue it, with `resume`), write the run folder, return the episode results."""
    check_out(cfg.out, cfg.overwrite, cfg.resume)
    if cfg.resume:
        finished = _resumed(cfg)
        if finished is not None:
            return finished
    plan = runner.RunPlan(
        run_fingerprint(asdict(cfg)), cfg.seed, cfg.episodes, cfg.out / TABLE,
        cfg.out / CHECKPOINT, checkpoint_seconds=cfg.checkpoint_seconds,
    )  # fmt: skip
    with ExitStack() as stack:
        staged: list[Path] = []  # a Minari source, imported into a temporary folder until all is checked
        ckpt = runner.start(plan, lambda: _fresh(cfg, stack, staged), resume=cfg.resume)
        hooks = _hooks(cfg, stack, ckpt.agent)
        _write_folder(cfg, ckpt, staged)
        outcome = _run(cfg, plan, ckpt, hooks)
    found = results(outcome.columns)
    failed = save_agent(cfg.out / AGENT, outcome.agent, tasks.get_spec(cfg.task), len(found))
    if failed is not None:
        print(f"timbrel: {cfg.out}: agent cannot be saved ({failed!r}); timbrel evaluate cannot run it",
              file=sys.stderr)  # fmt: skip
    plot_curve(found, cfg.out / "curve.png", f"{cfg.agent} on {cfg.task}, seed {cfg.seed}")
    plan.checkpoint.unlink(missing_ok=True)
    note = getattr(outcome.agent, "guard_note", lambda: None)()
    if note:
        print(f"timbrel: {note}", file=sys.stderr)
    return found


def check_out(out: Path, overwrite: bool, resume: bool) -> None:
    """Refuse an output folder that is a file, holds a dataset, or holds a run we may not touch."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: a file, not a folder: choose another --out")
    if (out / "manifest.json").exists():
        raise ValueError(f"{out} holds a dataset (manifest.json): write the run to another --out")
    held = [name for name in RUN_FILES if (out / name).exists()]
    others = sorted(p.name for p in out.iterdir() if p.name not in OURS) if out.is_dir() else []
    if others and not any((out / name).exists() for name in OURS):
        raise ValueError(
            f"{out}: a folder that holds no run but other files ({others[0]}, ...); write the run to a new "
            "or empty folder (--out)"
        )
    if held and not (overwrite or resume):
        raise ValueError(
            f"{out} already holds a run ({held[0]}): continue it with --resume, replace it with "
            "--overwrite, or choose another --out"
        )


def run_fingerprint(learn: dict[str, Any]) -> dict[str, Any]:
    """What a run is, from a `LearnConfig` as a dict: `mapping_episodes` only where the mapping is
    searched (the runs from before it existed keep their fingerprints)."""
    searched = learn.get("mapping_episodes") is not None
    return runner.fingerprint(learn, NOT_THE_RUN if searched else (*NOT_THE_RUN, "mapping_episodes"))


def check_same_run(cfg: LearnConfig) -> None:
    """For `resume`: the run in `cfg.out` must be of this config (its config.json), else a `ValueError`."""
    path = cfg.out / "config.json"
    if not path.exists():
        return
    try:
        theirs = run_fingerprint(files.loads_json(path.read_text(), "JSON")["learn"])
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(
            f"{path}: not a timbrel learn config ({exc}); use --overwrite to replace it"
        ) from None
    ours = run_fingerprint(asdict(cfg))
    if theirs != ours:
        remedy = "--resume continues the same run only; use --overwrite or another --out"
        raise runner.another_run(cfg.out, theirs, ours, remedy)


def _resumed(cfg: LearnConfig) -> list[EpisodeResult] | None:
    """With `resume`: refuse another run; the results of this one if it has all its episodes (and no
    checkpoint left), else None."""
    check_same_run(cfg)
    if (cfg.out / FORMAT_1_CHECKPOINT).exists():
        print(
            f"timbrel: ignoring {cfg.out / FORMAT_1_CHECKPOINT} (checkpoint format 1, written by an older "
            f"timbrel; this one reads {CHECKPOINT} only)",
            file=sys.stderr,
        )
    table = cfg.out / TABLE
    if (cfg.out / CHECKPOINT).exists() or not table.exists():
        return None
    columns = read_table(table)
    n = len(columns["episode"])
    if n > cfg.episodes:
        raise ValueError(f"{table} holds {n} episodes, more than --episodes {cfg.episodes}")
    if n < cfg.episodes:
        return None
    print(f"{cfg.out}: already finished ({n} episodes); nothing to resume", file=sys.stderr)
    return results(columns)


def _fresh(cfg: LearnConfig, stack: ExitStack, staged: list[Path]) -> tuple[Agent, gym.Env]:
    """A new agent (with its source, if any) and task; a Minari source is imported into `staged`."""
    spec = tasks.get_spec(cfg.task)
    source: InstanceSource | None = None
    if isinstance(cfg.source, list):
        from pipeline.transfer import IndexConfig, SourceSet, index_dataset

        indices = [index_dataset(p, spec, None, IndexConfig(merge=cfg.merge)) for p in cfg.source]
        source = SourceSet(indices, [f"dataset {p}" for p in cfg.source])
    elif cfg.source is not None:
        from pipeline.transfer import IndexConfig, SourceIndex, find_mapping, from_dataset

        folder, origin = cfg.source, f"dataset {cfg.source}"
        if cfg.minari is not None:
            folder = (
                Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="timbrel-"))) / "minari-source"
            )
            _import_minari(cfg.minari, folder)
            staged.append(folder)
            origin = f"Minari dataset {cfg.minari}"
        instances = replace(from_dataset(folder), origin=origin)
        if is_auto(cfg.mapping):  # learns alone first: the source comes with the mapping it searches
            from pipeline.experiments.auto_mapping import AutoMapping

            alone = make_agent(cfg.agent, spec, cfg.seed, cfg.options)
            episodes = cfg.mapping_episodes or DEFAULT_MAPPING_EPISODES
            auto = AutoMapping(alone, spec, instances, episodes, IndexConfig(merge=cfg.merge))
            return auto, tasks.make(cfg.task, seed=cfg.seed)
        mapping = find_mapping(instances.task, spec, None if cfg.mapping is None else Path(cfg.mapping))
        source = SourceIndex(mapping, instances, IndexConfig(merge=cfg.merge))
    agent = make_agent(cfg.agent, spec, cfg.seed, cfg.options, source)
    return agent, tasks.make(cfg.task, seed=cfg.seed)


def _import_minari(name: str, folder: Path) -> None:
    from pipeline.store.minari.importing import ImportConfig, import_minari

    import_minari(ImportConfig(name=name, out=folder, overwrite=True))


def _hooks(cfg: LearnConfig, stack: ExitStack, agent: Agent) -> list[RunHook]:
    """The run's `--record` and `--rerun` hooks, opened (and so checked) before the run folder is written."""
    spec = tasks.get_spec(cfg.task)
    hooks: list[RunHook] = []
    if cfg.record is not None:
        from pipeline.store import DatasetWriter, Recorder, RunInfo

        writer = stack.enter_context(
            DatasetWriter(cfg.record, RunInfo(spec, cfg.agent, agent.params(), cfg.seed))
        )
        hooks.append(Recorder(writer))
    if is_auto(cfg.mapping):
        from pipeline.experiments.auto_mapping import MappingFiles

        hooks.append(MappingFiles(cfg.out))
    return [*hooks, *rerun_hooks(stack, cfg.rerun, spec, agent, cfg.agent, cfg.seed)]


def _write_folder(cfg: LearnConfig, ckpt: Checkpoint, staged: list[Path]) -> None:
    """The run folder: an `overwrite`n run's files and evaluations gone, a saved agent of a run that goes
    on gone, task.json, config.json, the Minari source."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / AGENT).unlink(missing_ok=True)  # it is saved again when the run is finished
    if cfg.overwrite:
        for name in (*RUN_FILES, *SEARCH_FILES):
            (cfg.out / name).unlink(missing_ok=True)
        for folder in cfg.out.glob(f"{evaluate.PREFIX}*"):
            if (folder / evaluate.EVALUATION).is_file():
                shutil.rmtree(folder)
    (cfg.out / "task.json").write_text(tasks.get_spec(cfg.task).to_json())
    config = {"learn": asdict(cfg), "agent": ckpt.agent.params()}
    (cfg.out / "config.json").write_text(json.dumps(config, indent=2, default=str))  # paths as strings
    for folder in staged:
        shutil.rmtree(cfg.out / folder.name, ignore_errors=True)
        shutil.move(folder, cfg.out / folder.name)


class _Bar:
    """A run hook: the progress bar, and how many episodes the table holds (for the interrupt message)."""

    def __init__(self, cfg: LearnConfig, done: int, goals: int) -> None:
        self.done, self.goals = done, goals
        self.bar = tqdm(total=cfg.episodes, initial=done, desc=f"{cfg.agent} {cfg.task}", unit="ep",
                        disable=not cfg.progress)  # fmt: skip

    def on_transition(self, episode: int, step: int, transition: object) -> None:
        pass

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        self.done, self.goals = self.done + 1, self.goals + result.success
        self.bar.set_postfix(steps=result.steps, goals=self.goals)
        self.bar.update()


def _run(cfg: LearnConfig, plan: runner.RunPlan, ckpt: Checkpoint, hooks: list[RunHook]) -> runner.RunOutcome:
    bar = _Bar(cfg, len(ckpt.columns["episode"]), sum(ckpt.columns["success"]))
    with bar.bar:
        try:
            return runner.run(plan, ckpt, [*hooks, bar])
        except KeyboardInterrupt as exc:
            raise type(exc)(
                f"interrupted: {plan.table} keeps the {bar.done} finished episodes; "
                "add --resume to the same command to continue from the last checkpoint"
            ) from None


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
        found = main(replace(cfg, seed=seed, out=cfg.out / f"seed-{seed}", record=record, rerun=rerun))
        steps.append([r.steps for r in found])
        first.append(next((r.episode + 1 for r in found if r.success), 0))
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
