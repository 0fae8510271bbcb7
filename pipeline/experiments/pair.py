"""Any pair of tasks as an experiment: `timbrel experiment transfer --source S --target T`.

The experiment is built from the command line, not from the registry: on
the target task it runs

- `No transfer`: Fitted R-MAX alone (the baseline every t-test compares against);
- `TIMBREL from N S episodes`: Fitted R-MAX with the paper's TIMBREL (`transfer_guard=none`);
- `TIMBREL from N S episodes, guard`: the same with the default negative-transfer guard (docs/guard.md);
- `Sarsa`: Sarsa(lambda)/CMAC at the paper's parameters;
- `Random`: the uniformly random policy;

12 trials each by default, as the paper's figures. Each TIMBREL trial
transfers from its own source, N episodes Fitted R-MAX recorded on S with
the trial's seed (the paper's recipe; the two TIMBREL conditions share it).
Its results go to `OUT/transfer-S-to-T/`, resumable like every experiment.

The mapping is, in this order: `--mapping FILE`; the built-in one for the
pair (`pipeline/transfer/mappings/`); the identity, when both tasks have
the same variable names and the same action names. A file or the identity
is written to the experiment's folder as `mapping.toml`, which the trials
name; a rerun whose mapping differs from it is refused. With the built-in
mapping the conditions are exactly the paper's where the pair is one of its
own, so finished trials of the paper's figures in the same results folder
are reused (`reuse.py`).
"""

from __future__ import annotations

import os
import shlex
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pipeline import tasks
from pipeline.checks import check_count
from pipeline.experiments.paper import NO_TRANSFER, Claim, Experiment
from pipeline.experiments.settings import transfer_guard
from pipeline.experiments.trials import Condition, SourceRecipe, slugify
from pipeline.tasks.spec import TaskSpec
from pipeline.transfer.mapping import builtin_path, format_mapping, load_mapping, parse_mapping

MAPPING_FILE = "mapping.toml"
"""The mapping a pair experiment's trials use, in its folder (for a `--mapping` file or the identity)."""
SARSA, RANDOM = "Sarsa", "Random"


@dataclass(frozen=True)
class PairConfig:
    """What `timbrel experiment transfer` runs: the pair, the source's size, the target learner's options."""

    source: str
    """Source task: a built-in id or a task file (passed to `pipeline.tasks.resolve`)."""
    target: str
    """Target task, the same way."""
    source_episodes: int = 100
    """Episodes of each trial's source, recorded by Fitted R-MAX on the source task (the paper: 100)."""
    episodes: int = 1000
    """Target episodes per trial, every condition (the paper: 1000)."""
    mapping: Path | None = None
    """Inter-task mapping file; None: the built-in one for the pair, else the identity where it applies."""
    options: dict[str, Any] = field(default_factory=dict)
    """Fitted R-MAX config fields (and `preset`) of the target's Fitted R-MAX conditions; sources keep
    their task's defaults."""
    trials: int = 12
    """Trials per condition (the paper: 12)."""

    def __post_init__(self) -> None:
        check_count("--source-episodes", self.source_episodes, 1)
        check_count("--episodes", self.episodes, 1)
        check_count("--trials", self.trials, 1)
        if "transfer_guard" in self.options:
            raise ValueError(
                "--set transfer_guard: the experiment runs TIMBREL both without the guard and with the "
                "default one; leave transfer_guard out"
            )


@dataclass(frozen=True)
class MappingChoice:
    """The mapping the pair's transfer conditions use, and where it comes from."""

    origin: str
    """`built-in FILE`, `FILE` (the user's) or `identity` (said in the plan)."""
    text: str | None
    """The text to keep as the experiment's `mapping.toml`; None: the built-in mapping, named by no file."""


def choose_mapping(source: TaskSpec, target: TaskSpec, path: Path | None) -> MappingChoice:
    """The mapping for the pair (checked against both tasks), or a `ValueError` saying what to pass."""
    if path is not None:
        load_mapping(path, source, target)  # every problem is a one-line error naming the file
        return MappingChoice(str(path), Path(path).read_text(encoding="utf-8"))
    builtin = builtin_path(source, target)
    if builtin is not None:
        return MappingChoice(f"built-in {builtin.name}", None)
    if set(source.variable_names) == set(target.variable_names) and set(source.action_names) == set(
        target.action_names
    ):
        pairs = tuple((v, v) for v in target.variable_names)
        actions = tuple((a, a) for a in target.action_names)
        comment = (
            f"The identity mapping {source.id} -> {target.id}: both tasks have the same variable and action "
            "names.\nWritten by `timbrel experiment transfer`; its trials transfer through this file."
        )
        text = format_mapping(source, target, ((pairs, actions),), comment)
        load_mapping_text(text, source, target)
        return MappingChoice("identity", text)
    raise ValueError(
        f"no built-in mapping from task {source.id!r} to task {target.id!r}, and their variable or action "
        f"names differ (no identity mapping); write a mapping file (see `timbrel mapping --help`) and pass "
        f"it with --mapping FILE"
    )


def load_mapping_text(text: str, source: TaskSpec, target: TaskSpec) -> None:
    """Check a mapping's text as a file would be checked."""
    parse_mapping(tomllib.loads(text), source, target, "identity mapping")


def experiment_name(source: TaskSpec, target: TaskSpec) -> str:
    """The experiment's folder name under `--out`, e.g. `transfer-mc2d-standard-to-mc3d`."""
    return slugify(f"transfer {source.id} to {target.id}")


def pair_experiment(cfg: PairConfig, mapping_path: Path | None, command: str = "") -> Experiment:
    """The experiment of `cfg`; its transfer conditions name `mapping_path` (None: the built-in one)."""
    source, target = tasks.resolve(cfg.source), tasks.resolve(cfg.target)
    from pipeline.agents.fitted_rmax.config import resolve_config

    resolve_config(target, cfg.options)  # a bad --set or --preset is an error now, not in a worker
    recipe = SourceRecipe(cfg.source, "fitted-rmax", cfg.source_episodes)
    timbrel = f"TIMBREL from {cfg.source_episodes} {source.id} episodes"
    default_guard = transfer_guard("fitted-rmax", {})
    assert default_guard is not None

    def rmax(label: str, guard: str | None = None) -> Condition:
        transfer = guard is not None
        return Condition(
            label=label, task=cfg.target, agent="fitted-rmax", episodes=cfg.episodes,
            options={**cfg.options, "transfer_guard": guard} if transfer else dict(cfg.options),
            source=recipe if transfer else None, mapping=mapping_path if transfer else None,
        )  # fmt: skip

    guarded = f"{timbrel}, guard"
    conditions = (
        rmax(NO_TRANSFER),
        rmax(timbrel, "none"),
        rmax(guarded, default_guard),
        Condition(label=SARSA, task=cfg.target, agent="sarsa", episodes=cfg.episodes),
        Condition(label=RANDOM, task=cfg.target, agent="random", episodes=cfg.episodes),
    )
    return Experiment(
        name=experiment_name(source, target),
        title=f"TIMBREL from {cfg.source_episodes} {source.id} episodes vs no transfer, Sarsa and random, "
        f"{target.id}",
        conditions=conditions,
        baseline=NO_TRANSFER,
        trials=cfg.trials,
        claims=(
            Claim(
                "(question) TIMBREL takes fewer steps per episode over episodes 1-20 than no transfer",
                "early_mean",
                (timbrel, NO_TRANSFER),
                20,
                "lower, p < 0.05",
            ),
            Claim(
                "(question) TIMBREL with the guard is not worse than no transfer (one-sided Welch p >= 0.05)",
                "not_worse",
                (guarded, NO_TRANSFER),
                0.05,
                "p >= 0.05",
            ),
        ),
        hidden=True,
        command=command,
    )


def command_line(cfg: PairConfig) -> str:
    """The `timbrel experiment transfer` command that runs `cfg` (the report names it)."""
    words = ["timbrel", "experiment", "transfer", "--source", cfg.source, "--target", cfg.target]
    words += ["--source-episodes", str(cfg.source_episodes), "--episodes", str(cfg.episodes)]
    if cfg.mapping is not None:
        words += ["--mapping", str(cfg.mapping)]
    options = dict(cfg.options)
    if "preset" in options:
        words += ["--preset", str(options.pop("preset"))]
    for name, value in sorted(options.items()):
        words += ["--set", f"{name}={value}"]
    return shlex.join(words)


def prepare(cfg: PairConfig, out: Path, write: bool = True) -> tuple[Experiment, MappingChoice]:
    """The experiment of `cfg` in results folder `out`, its mapping kept in its folder (`write`: now;
    else only checked against what is there). A kept mapping other than this one is a `ValueError`."""
    source, target = tasks.resolve(cfg.source), tasks.resolve(cfg.target)
    choice = choose_mapping(source, target, cfg.mapping)
    folder = out.resolve() / experiment_name(source, target)  # absolute, as the trials' folders
    kept = folder / MAPPING_FILE
    if choice.text is not None:
        if kept.is_file() and kept.read_text(encoding="utf-8") != choice.text:
            raise ValueError(
                f"{kept}: the trials in {folder} transfer through this mapping, not {choice.origin}'s; "
                f"use another --out, or delete {folder} to rerun them"
            )
        if write and not kept.is_file():
            folder.mkdir(parents=True, exist_ok=True)
            tmp = kept.with_name(f".{kept.name}.{os.getpid()}.tmp")
            tmp.write_text(choice.text, encoding="utf-8")
            os.replace(tmp, kept)
    mapping_path = kept if choice.text is not None else None
    return pair_experiment(cfg, mapping_path, command_line(cfg)), choice


def timing_stage(choice: MappingChoice) -> Callable[[Condition, Path], Condition]:
    """For a timing run in a scratch folder: a condition that names a kept mapping names a copy there
    (the experiment's own `mapping.toml` need not exist yet: a dry run writes nothing)."""

    def stage(condition: Condition, scratch: Path) -> Condition:
        if condition.mapping is None or choice.text is None:
            return condition
        copy = scratch / MAPPING_FILE
        copy.write_text(choice.text, encoding="utf-8")
        return replace(condition, mapping=copy)

    return stage
