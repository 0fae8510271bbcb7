"""The parsers of `timbrel experiment`, `summarize` and `reproduce`: the experiments and their results."""

from __future__ import annotations

import argparse
import shutil
import textwrap
from pathlib import Path

from pipeline.cli.args import (
    add_merge,
    add_quiet,
    count,
    file_path,
    folder_path,
    path,
    seconds,
    task,
)


def experiments_description() -> str:
    """`timbrel experiment --help`'s description: every experiment of the registry, one a line."""
    from pipeline.experiments.registry import EXPERIMENTS

    width = shutil.get_terminal_size().columns - 2  # as argparse wraps the rest of the help

    column = max(map(len, [*EXPERIMENTS, "all"])) + 2

    def fill(text: str, indent: str = "", hang: str = "") -> str:
        return textwrap.fill(text, width, initial_indent=indent, subsequent_indent=hang)

    def item(name: str, text: str) -> str:
        return fill(f"{name:<{column}}{text}", "  ", " " * (2 + column))

    lines = [
        fill(
            "Run the paper's experiments (Section 6) as sets of independent trials, then analyse them in "
            "OUT/NAME/: a figure gets per-episode tables, curves.png, ttests.csv, success.csv, "
            "wall_time.csv and report.md; the sensitivity map (where transfer pays: the transfer benefit "
            "in mean steps over episodes 1-20 and 1-50, TIMBREL minus no transfer, with Welch p, trials "
            "reaching the goal and the baseline's first-goal episode, per setting of the target learner) "
            "gets sensitivity.csv, sensitivity-1-20.png, sensitivity-1-50.png and report.md. Rerunning the "
            "same command resumes: finished trials are never run again."
        ),
        "",
        "NAME is one of:",
    ]
    for e in EXPERIMENTS.values():
        episodes = sorted({c.episodes for c in e.conditions})
        span = f"{episodes[0]}" if len(episodes) == 1 else f"{episodes[0]}-{episodes[-1]}"
        size = f"{len(e.conditions)} conditions x {e.trials} trials of {span} episodes"
        lines.append(item(e.name, f"{e.title} ({size}{'; not in all' if e.hidden else ''})"))
    figures = ", ".join(e.name for e in EXPERIMENTS.values() if not e.hidden)
    lines += [
        item("all", f"every paper figure: {figures}"),
        item(
            "transfer",
            "any pair of tasks (--source, --target): no transfer, TIMBREL (guard none), TIMBREL with the "
            "default guard, Sarsa(lambda)/CMAC and random, 12 trials x 1000 episodes by default, in "
            "OUT/transfer-SOURCE-to-TARGET/; not in all",
        ),
        "",
    ]
    lines.append(
        fill(
            "The figures run the paper's TIMBREL (transfer_guard=none); --set transfer_guard=on runs them "
            "with the negative-transfer guard (docs/guard.md)."
        )
    )
    lines += [
        "",
        fill(
            "transfer's mapping is --mapping FILE, else the built-in one for the pair, else the identity "
            "when both tasks have the same variable and action names (kept as OUT/NAME/mapping.toml). Each "
            "TIMBREL trial records its own source: --source-episodes of Fitted R-MAX on the source task, "
            "seeded as the trial. Before it runs, transfer prints the trials and an estimate of their CPU "
            "time, made by timing the first --timing-episodes episodes of each condition (and of its "
            "source) on one seed and scaling them up; --dry-run stops there and writes nothing (it works "
            "for every NAME). Example: timbrel experiment transfer --source mc2d-standard --target "
            "mc2d-highpower --episodes 100 --dry-run"
        ),
    ]
    return "\n".join(lines)


def add_experiment(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel experiment`."""
    p = sub.add_parser(
        "experiment",
        help="reproduce a figure of the paper: resumable trials, plot, t-tests, report.md",
        describe=experiments_description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", metavar="NAME", help="an experiment listed above, or all")
    p.add_argument(
        "--trials", type=count(1), default=None, help="trials per condition (default: the paper's 12)"
    )
    p.add_argument(
        "--episodes", type=count(1), default=None,
        help="episodes per trial for every condition (default: the paper's: 1000; Sarsa in fig3: 20000)",
    )  # fmt: skip
    p.add_argument(
        "--workers", type=count(1), default=2, help="trials run at once (default: 2; 1: in this process)"
    )
    p.add_argument(
        "--backend", choices=["local", "ray"], default="local",
        help="local: worker processes on this machine (default); ray: Ray tasks (pip install 'timbrel[ray]')",
    )  # fmt: skip
    p.add_argument("--address", default=None, help="with --backend ray: an existing cluster (e.g. auto)")
    p.add_argument(
        "--out",
        type=folder_path,
        default=Path("datasets/results"),
        help="results folder (default: datasets/results)",
    )
    p.add_argument("--seed", type=count(0), default=0, help="trial k uses seed SEED + k (default: 0)")
    p.add_argument(
        "--only", action="append", metavar="CONDITION",
        help="run only this condition (its label or folder name, e.g. sarsa); repeatable; the report "
        "still lists every condition",
    )  # fmt: skip
    p.add_argument(
        "--checkpoint-seconds", type=seconds, default=120.0,
        help="pickle each running trial's agent and task this often, so a rerun continues it after a kill "
        "(default: 120; 0: never, a killed trial restarts)",
    )  # fmt: skip
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field in every target Fitted R-MAX condition, e.g. "
        "--set breadth=0.3 (repeatable; sources keep their defaults); results differ: use a new --out",
    )  # fmt: skip
    p.add_argument(
        "--dry-run", action="store_true",
        help="print the trials to run and an estimate of their CPU time, then stop: nothing is written",
    )  # fmt: skip
    p.add_argument(
        "--timing-episodes", type=count(0), default=None, metavar="K",
        help="episodes of each condition (and source) the estimate times (default: 3 for transfer and "
        "--dry-run, else no timing run; 0: no estimate)",
    )  # fmt: skip
    p.add_argument(
        "--task", type=task, default=None, metavar="TASK",
        help="sensitivity only: map exploration threshold x breadth on this task (an id or FILE.toml), "
        "without transfer, around its own settings (a new task: the default rule, docs/design.md), into "
        "OUT/sensitivity-TASK/; choose settings on seeds apart from the ones you report (--seed); "
        "default: mc3d, the paper's map with transfer",
    )  # fmt: skip
    add_merge(p, default=None)
    add_quiet(p)
    pair = p.add_argument_group("experiment transfer (any pair of tasks)")
    pair.add_argument("--source", metavar="TASK", help="source task: a task id (see `timbrel tasks`)")
    pair.add_argument("--target", metavar="TASK", help="target task: a task id")
    pair.add_argument(
        "--mapping", type=file_path, default=None, metavar="FILE",
        help="inter-task mapping file (default: the built-in one for the pair, else the identity when "
        "both tasks have the same variable and action names)",
    )  # fmt: skip
    pair.add_argument(
        "--source-episodes", type=count(1), default=None, metavar="N",
        help="episodes of each trial's source, Fitted R-MAX on the source task (default: 100, the paper's)",
    )  # fmt: skip
    pair.add_argument(
        "--preset", default=None,
        help="Fitted R-MAX preset of the target's learners (default: the target's; see `timbrel learn "
        "--help`); --set overrides its fields",
    )  # fmt: skip
    return p


def add_summarize(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel summarize`."""
    p = sub.add_parser(
        "summarize",
        help="fold results folders into one CSV row per transfer condition against its baseline",
        description="For every condition folder with finished trials under FOLDER (searched recursively), "
        "pair each transfer condition with the condition without transfer beside it and write one row: "
        "mean steps over episodes 1-20 (and 11-20, and the last 10) with and without transfer, Welch's p, "
        "trials reaching the goal, median first-goal episodes, the settings and the commits the trials "
        "ran with (for a task whose rewards are not all -1: its return, higher is better, and success by "
        "its rule, in a CSV of its own). Rows of folders already in OUT are replaced, others kept: a "
        "probe's numbers survive its raw trials being deleted.",
    )
    p.add_argument("folders", type=path, nargs="+", metavar="FOLDER", help="results folder(s)")
    p.add_argument(
        "--out", type=file_path, default=Path("datasets/results/readings.csv"),
        help="summary CSV to write or extend (default: datasets/results/readings.csv)",
    )  # fmt: skip
    p.add_argument(
        "--root", type=folder_path, default=None,
        help="folder names in the CSV are relative to this (default: the CSV's folder)",
    )  # fmt: skip
    return p


def add_reproduce(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel reproduce`."""
    p = sub.add_parser(
        "reproduce",
        help="run a committed trial again from its done marker and compare the tables",
        description="Rebuild the condition and seed a trial's done marker (trial-k.json) records, run the "
        "trial again in a temporary folder (its source recorded afresh) and compare every column of the "
        "new table with the committed trial-k.parquet but seconds. Prints 'identical' or the first "
        "difference; exits 1 if any trial differs. Example: timbrel reproduce "
        "datasets/results/fig4a/no-transfer/trial-03.json --episodes 50",
    )
    p.add_argument("markers", type=file_path, nargs="+", metavar="TRIAL.json", help="done marker(s)")
    p.add_argument(
        "--episodes", type=count(1), default=None,
        help="compare only the first N episodes (default: all of them)",
    )  # fmt: skip
    return p
