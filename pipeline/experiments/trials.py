"""Conditions and trials: one trial is one seed of one condition, run by the runner into its own files.

Files of trial k of a condition, in the condition's folder:

- `trial-k.starts`: one JSON line per start (time, pid, first episode): how
  often it was run.
- `trial-k.partial.parquet`: the episodes so far (`table.py`), rewritten
  atomically every few seconds while it runs (a kill loses at most those
  seconds of the table).
- `trial-k.ckpt.pkl`: the runner's checkpoint (`checkpoint.py`), every few
  minutes; a rerun continues from it, exactly (same table, same agent).
- `trial-k.parquet` then `trial-k.json`: the finished table and the done
  marker (condition, seed, wall time, outcome). A trial with a done marker is
  never run again; one of another condition or seed is refused
  (`runner.another_run`).

Checkpoints are pickles: load results folders you trust only.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import subprocess
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

import pipeline
from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.core import InstanceSource
from pipeline.core.agent import Agent
from pipeline.experiments import runner
from pipeline.experiments.runner import RunPlan, another_run, fingerprint
from pipeline.experiments.settings import DEFAULT_MAPPING_EPISODES, index_settings, is_auto, transfer_guard
from pipeline.experiments.sources import recording
from pipeline.experiments.table import Columns, write_json, write_table
from pipeline.transfer import IndexConfig, SourceSet, from_dataset, index_dataset


@dataclass(frozen=True)
class SourceRecipe:
    """How to record a source dataset: a learner run on a source task (one dataset per trial seed)."""

    task: str
    """Source task id, e.g. `mc2d-standard`."""
    agent: str = "fitted-rmax"
    """Agent that learns the source task while it is recorded."""
    episodes: int = 100
    """Source episodes to record."""
    options: dict[str, Any] = field(default_factory=dict)
    """The source agent's config fields."""

    @property
    def slug(self) -> str:
        return slugify(f"{self.task}-{self.agent}-{self.episodes}ep-{_options_slug(self.options)}")


@dataclass(frozen=True)
class Condition:
    """One line of a figure: an agent on a task, with or without transfer, for some episodes."""

    label: str
    """Name in plots, tables and the report, e.g. `TIMBREL, 100 source episodes`."""
    task: str
    """Target task id."""
    agent: str
    """Agent name in `pipeline.agents.AGENTS`."""
    episodes: int = 1000
    """Episodes per trial."""
    options: dict[str, Any] = field(default_factory=dict)
    """The agent's config fields; empty: the paper's defaults."""
    source: SourceRecipe | None = None
    """Record this source (once per seed, then reused) and transfer from it."""
    source_dataset: Path | None = None
    """An existing source dataset to transfer from, instead of a recipe."""
    mapping: Path | str | None = None
    """Inter-task mapping file; None: the transfer stage's default for the two tasks; `"auto"`: learn alone
    for `mapping_episodes` episodes, search the mapping from them, then transfer (`auto_mapping.py`)."""
    mapping_episodes: int | None = None
    """With `mapping="auto"`: episodes alone before the search (None: 1), the trial's first episodes."""
    more_sources: tuple[SourceRecipe, ...] = ()
    """Further sources, transferred from together with `source` (`pipeline.transfer.SourceSet`), each
    through its built-in mapping."""
    index: dict[str, Any] = field(default_factory=dict)
    """Source index settings (`pipeline.transfer.IndexConfig` fields, e.g. `merge`); empty: its defaults."""

    @property
    def slug(self) -> str:
        return slugify(self.label)

    @property
    def transfers(self) -> bool:
        return self.source is not None or self.source_dataset is not None

    @property
    def searches(self) -> bool:
        """Whether the mapping is searched from the trial's first episodes (`mapping="auto"`)."""
        return is_auto(self.mapping)

    def __post_init__(self) -> None:
        if self.searches and not self.transfers:
            raise ValueError(f"condition {self.label!r}: mapping 'auto' needs a source to search from")
        if self.mapping_episodes is not None and not self.searches:
            raise ValueError(f"condition {self.label!r}: mapping_episodes is for mapping 'auto'")

    def fingerprint(self) -> dict[str, Any]:
        """What must match for a finished trial to count for this condition (JSON-safe).

        A transfer condition records the source index settings in effect, defaults included, so a
        change of default never passes an older trial off as this one; one without transfer has none.
        So is the transfer guard in effect (`guard`), but for the paper's `none`: the trials from before
        the guard ran without one and keep their fingerprints; without transfer it does nothing.
        """
        data = asdict(self)
        data["options"] = {k: v for k, v in self.options.items() if k != "transfer_guard"}
        guard = transfer_guard(self.agent, self.options) if self.transfers else None
        if guard not in (None, "none"):
            data["guard"] = guard
        if self.transfers:
            data["index"] = index_settings(self.index)
        else:
            del data["index"]
        if self.searches:  # only then: the committed conditions' fingerprints have no such key
            data["mapping_episodes"] = self.mapping_episodes or DEFAULT_MAPPING_EPISODES
        else:
            del data["mapping_episodes"]
        if not self.more_sources:
            del data["more_sources"]  # the trials from before there could be several keep their fingerprints
        return fingerprint(data)


@dataclass(frozen=True)
class TrialJob:
    """One trial to run: everything a worker process (or a Ray task) needs, picklable."""

    condition: Condition
    """The condition."""
    trial: int
    """Trial index within the condition, from 0."""
    seed: int
    """Seed of the task's start perturbation and of the agent (and of its source)."""
    folder: Path
    """The condition's folder."""
    sources: Path
    """Folder of recorded source datasets, shared by every experiment."""
    flush_seconds: float = 2.0
    """Rewrite the partial table at most this often."""
    checkpoint_seconds: float = 120.0
    """Pickle the agent and the task between episodes at most this often (0: never; a kill restarts)."""

    @property
    def key(self) -> str:
        return f"{self.condition.slug}/trial-{self.trial:02d}"

    def path(self, suffix: str) -> Path:
        return self.folder / f"trial-{self.trial:02d}{suffix}"


@dataclass(frozen=True)
class TrialOutcome:
    """What a finished trial sends back to the driver (which writes the final files)."""

    columns: Columns
    """The per-episode table, by column (`table.py`)."""
    wall_seconds: float
    """Wall time of the whole trial, source building included."""
    agent_params: dict[str, Any]
    """The agent's parameters."""


def slugify(text: str) -> str:
    return re.sub(r"[^a-z0-9.]+", "-", text.lower()).strip("-")


def _options_slug(options: Mapping[str, Any]) -> str:
    return "-".join(f"{k}={v}" for k, v in sorted(options.items())) or "defaults"


# --- files ---------------------------------------------------------------------
def done_marker(job: TrialJob) -> dict[str, Any] | None:
    """The done marker of a finished trial, None if it has none; an error if it belongs to another run."""
    path = job.path(".json")
    if not path.exists():
        return None
    try:
        marker = json.loads(path.read_text())
        theirs = {**marker["condition"], "seed": marker["seed"]}
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a trial done marker ({exc}); delete it to rerun that trial") from None
    ours = {**job.condition.fingerprint(), "seed": job.seed}
    if theirs != ours or not job.path(".parquet").exists():
        remedy = f"use another --out folder, or delete {job.folder} to rerun that condition"
        raise another_run(path, theirs, ours, remedy)
    return dict(marker)


@functools.cache
def source_commit() -> str | None:
    """The git commit of the source tree this runs from (None if it is not a checkout, e.g. a wheel).

    Recorded in each done marker, so a results folder says which code ran each trial (trials of one
    experiment can span several commits when it is resumed).
    """
    root = Path(pipeline.__file__).resolve().parents[1]
    if not (root / "pyproject.toml").is_file():
        return None
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def finish(job: TrialJob, outcome: TrialOutcome) -> dict[str, Any]:
    """Write a finished trial's table, then its done marker; returns the marker.

    The marker says whether the last episode succeeded (`final_success`) and which episode (0-based)
    first did (`first_success_episode`), by the task's rule; `final_goal` and `first_goal_episode` are
    the same, under the names the markers before the task layer have (`marker_success` reads either).
    """
    successes = outcome.columns["success"]
    final = bool(successes[-1]) if successes else False
    first = next((i for i, g in enumerate(successes) if g), None)
    marker = {
        "condition": job.condition.fingerprint(),
        "trial": job.trial,
        "seed": job.seed,
        "episodes": len(successes),
        "wall_seconds": outcome.wall_seconds,
        "final_success": final,
        "first_success_episode": first,
        "final_goal": final,
        "first_goal_episode": first,
        "agent_params": outcome.agent_params,
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "timbrel": pipeline.__version__,
        "commit": source_commit(),
    }
    metadata = {"timbrel.trial": json.dumps(marker, default=str)}
    write_table(outcome.columns, job.path(".parquet"), metadata)
    write_json(marker, job.path(".json"))
    job.path(".partial.parquet").unlink(missing_ok=True)
    job.path(".ckpt.pkl").unlink(missing_ok=True)
    return marker


def marker_success(marker: Mapping[str, Any]) -> tuple[bool, int | None]:
    """(the last episode succeeded, the first successful episode, 1-based or None) of a done marker,
    new (`final_success`) or from before the task layer (`final_goal`, where success was the goal)."""
    final = marker["final_success"] if "final_success" in marker else marker["final_goal"]
    first = (
        marker["first_success_episode"] if "first_success_episode" in marker else marker["first_goal_episode"]
    )
    return bool(final), None if first is None else int(first) + 1


# --- running one trial ---------------------------------------------------------
def record_source(recipe: SourceRecipe, seed: int, dataset: Path) -> list[float]:
    """Record `recipe`'s source of `seed` into `dataset` (written aside, then moved into place, with its
    `.complete` marker); returns each episode's wall seconds. A dataset already complete is kept."""
    tmp = dataset.with_name(f".{dataset.name}.{os.getpid()}.tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    learner = make_agent(recipe.agent, tasks.resolve(recipe.task), seed, recipe.options or None)
    with recording(tmp, recipe.task, recipe.agent, learner, recipe.episodes, seed, mode="overwrite") as trial:
        seconds = [result.seconds for result in trial]
    (tmp / ".complete").write_text(json.dumps(asdict(recipe), default=str))
    try:
        os.replace(tmp, dataset)
    except OSError:  # another worker recorded the same source (same recipe and seed) meanwhile: keep it
        if not (dataset / ".complete").exists():
            raise
        shutil.rmtree(tmp, ignore_errors=True)
    return seconds


def source_for(job: TrialJob) -> InstanceSource | None:
    """The condition's instance source: its dataset (recorded once per seed if a recipe) and mapping."""
    cond = job.condition
    if not cond.transfers:
        return None
    mapping = cond.mapping
    assert not is_auto(mapping), "a searched mapping has no source before its search (_fresh)"
    target = tasks.resolve(cond.task)
    index = index_dataset(source_dataset(job), target, mapping, IndexConfig(**cond.index))
    if not cond.more_sources:
        return index
    more = [
        index_dataset(recorded(job, r), target, None, IndexConfig(**cond.index)) for r in cond.more_sources
    ]
    return SourceSet([index, *more])


def source_dataset(job: TrialJob) -> Path:
    """The condition's source dataset folder, recorded first (once per seed) if it comes from a recipe."""
    cond = job.condition
    dataset = cond.source_dataset
    if dataset is None:
        assert cond.source is not None
        dataset = recorded(job, cond.source)
    return dataset


def recorded(job: TrialJob, recipe: SourceRecipe) -> Path:
    """The recipe's source dataset for the job's seed, recorded first if it is not there yet."""
    dataset = source_path(job.sources, recipe, job.seed)
    if not (dataset / ".complete").exists():
        record_source(recipe, job.seed, dataset)
    return dataset


def source_path(sources: Path, recipe: SourceRecipe, seed: int) -> Path:
    """Where the source of `recipe` for `seed` is recorded in the shared sources folder."""
    return sources / recipe.slug / f"seed-{seed}"


def plan_for(job: TrialJob) -> RunPlan:
    """The runner's plan of a trial: its condition's fingerprint, its files, its episodes."""
    cond = job.condition
    return RunPlan(
        cond.fingerprint(), job.seed, cond.episodes, job.path(".partial.parquet"), job.path(".ckpt.pkl"),
        job.flush_seconds, job.checkpoint_seconds,
    )  # fmt: skip


def _fresh(job: TrialJob) -> tuple[Agent, gym.Env]:
    cond = job.condition
    spec = tasks.resolve(cond.task)
    if cond.searches:  # alone first: the source comes with the mapping searched from those episodes
        from pipeline.experiments.auto_mapping import AutoMapping

        alone = make_agent(cond.agent, spec, job.seed, cond.options)
        instances = from_dataset(source_dataset(job))
        episodes = cond.mapping_episodes or DEFAULT_MAPPING_EPISODES
        agent: Agent = AutoMapping(alone, spec, instances, episodes, IndexConfig(**cond.index))
    else:
        agent = make_agent(cond.agent, spec, job.seed, cond.options, source_for(job))
    return agent, tasks.make(spec, seed=job.seed)


def run_trial_job(job: TrialJob, report: Callable[[int], None] = lambda n: None) -> TrialOutcome:
    """Run one trial through the runner, from its checkpoint if it has one; `report(n)` hears of every
    n finished episodes. The driver writes its final table and done marker (`finish`)."""
    job.folder.mkdir(parents=True, exist_ok=True)
    plan = plan_for(job)
    ckpt = runner.start(plan, lambda: _fresh(job))
    with job.path(".starts").open("a") as f:
        line = {"started_at": time.time(), "pid": os.getpid(), "host": os.uname().nodename}
        f.write(json.dumps({**line, "from_episode": len(ckpt.columns["episode"])}) + "\n")
    hooks = []
    if job.condition.searches:  # trial-k.mapping-search.json and trial-k.mapping.toml
        from pipeline.experiments.auto_mapping import MappingFiles

        hooks.append(MappingFiles(job.folder, job.path(".").name, say=False))
    outcome = runner.run(plan, ckpt, hooks, report=report)
    return TrialOutcome(outcome.columns, outcome.wall_seconds, outcome.agent.params())
