"""The arguments of each `timbrel` command (`pipeline.cli` wires each to its body in `pipeline.commands`).

Each `add_NAME(sub)` adds subcommand NAME to `sub` and returns its parser. Every number and path
is checked here, at the boundary (`count`, `seconds`, `path`): a bad one is a one-line error naming
the argument, exit status 2 (`OneLineParser`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import pipeline


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (no usage block), exit status 2.

    `describe`, if given, writes the description when help is shown: a description drawn from modules
    too heavy to import for every command line (the experiments registry) costs only its own `--help`.
    """

    def __init__(self, *args: Any, describe: Callable[[], str] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.describe = describe

    def format_help(self) -> str:
        if self.describe is not None:
            self.description = self.describe()
        return super().format_help()

    def error(self, message: str) -> NoReturn:
        line = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {line} (see {self.prog} --help)\n")


def count(minimum: int) -> Callable[[str], int]:
    """An argparse type: a whole number >= `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def seconds(text: str) -> float:
    """An argparse type: a finite number of seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0, got {text!r}")
    return value


def path(text: str, expect: str = "file or folder") -> Path:
    """An argparse type: a non-empty path that is no FIFO, device or socket (opening one blocks or never
    ends), checked up front for every input and output; an empty one would silently mean the current
    folder. `file_path` and `folder_path` say what else the path must be."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"a path cannot hold a NUL character: {text!r}")
    from pipeline.core import files  # here, not at the top: `--help` imports no NumPy (pipeline.core's)

    found = files.special_kind(Path(text))
    if found:
        raise argparse.ArgumentTypeError(f"{text}: {found}, not a regular {expect}; pass a {expect} path")
    return Path(text)


def file_path(text: str) -> Path:
    """An argparse type: a `path` that is not a folder (a file to read, or to write or overwrite)."""
    value = path(text, "file")
    if value.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: a folder, not a file; pass a file path")
    return value


def mapping_file(text: str) -> Path | str:
    """An argparse type: `--mapping`'s `auto` (the string, a search), else a `file_path`."""
    return "auto" if text == "auto" else file_path(text)


def folder_path(text: str) -> Path:
    """An argparse type: a `path` for an output folder, never the file system's root (writing there
    would mix our files with the system's)."""
    value = path(text, "folder")
    if value.resolve() == Path(value.resolve().anchor):
        raise argparse.ArgumentTypeError(f"{text}: the file system's root; pass a folder of its own")
    return value


def port(text: str) -> int:
    """An argparse type: a TCP port for the web viewer (PORT+1 must be one too)."""
    value = count(1)(text)
    if value > 65534:
        raise argparse.ArgumentTypeError(f"must be <= 65534 (PORT+1 is used too), got {value}")
    return value


def add_quiet(p: argparse.ArgumentParser) -> None:
    """`--quiet`, the one silence flag of every command with progress bars."""
    p.add_argument(
        "--quiet", action="store_true", help="no progress bars (they are drawn only on a terminal anyway)"
    )


def new_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    """The top-level parser and its subcommand group."""
    parser = OneLineParser(
        prog="timbrel",
        description="TIMBREL: transfer instances from a source task into Fitted R-MAX on a target task "
        "(Taylor, Jong & Stone, ECML 2008).",
    )
    parser.add_argument("--version", action="version", version=f"timbrel {pipeline.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    return parser, sub


def add_tasks(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel tasks`."""
    p = sub.add_parser(
        "tasks",
        help="list the built-in tasks, or check a task file and print its spec",
        description="Without FILE: a table of the built-in tasks (the paper's four Mountain Car tasks and "
        "the Gymnasium families), their Gymnasium ids, step limits, rewards, discounts, success rules, "
        "variables and actions. With FILE.toml: check that task file (one line naming the key that is "
        "wrong) and print the spec it describes; every --task takes such a file. See docs/tasks.md.",
    )
    p.add_argument("file", nargs="?", type=file_path, metavar="FILE.toml", help="a task file to check")
    return p


def add_demo(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel demo`."""
    p = sub.add_parser(
        "demo",
        help="record a source task, transfer to the target, compare, plot and replay (under 3 minutes)",
        description="Record mc2d-standard with Fitted R-MAX, learn mc3d at the `original` preset with and "
        "without TIMBREL on the same seeds in two processes, print a comparison table, save "
        "OUT/comparison.png and write OUT/timbrel.rrd.",
    )
    p.add_argument(
        "--out",
        type=folder_path,
        default=Path("demo-out"),
        help="output folder, overwritten (default: demo-out)",
    )
    p.add_argument("--source-episodes", type=count(1), default=100, help="source episodes (default: 100)")
    p.add_argument(
        "--target-episodes", type=count(1), default=20, help="target episodes per trial (default: 20)"
    )
    p.add_argument("--trials", type=count(1), default=1, help="target trials per condition (default: 1)")
    p.add_argument("--seed", type=count(0), default=0, help="first seed; trials use SEED.. (default: 0)")
    p.add_argument("--no-rerun", action="store_true", help="do not write the rerun recording")
    add_quiet(p)
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field of the target learner, e.g. --set grid_points=4 "
        "for a faster, coarser demo (repeatable)",
    )  # fmt: skip
    return p


def add_bench(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel bench`."""
    p = sub.add_parser(
        "bench",
        help="measure speed against baselines run in the same process",
        description="Print a table of our speed next to a baseline measured in the same run, with the ratio.",
    )
    p.add_argument(
        "names",
        nargs="*",
        help="benchmarks to run (default: all): store, agent, memory, transfer, mapping, replay, cli",
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run, numbers not meaningful)")
    p.add_argument(
        "--full", action="store_true", help="also the expensive rows (transfer: 12 x 1000-episode trials)"
    )
    p.add_argument("--seed", type=count(0), default=0, help="seed of the benchmark runs (default: 0)")
    add_quiet(p)
    return p


MERGES = ("pairs", "nearest", "whole-pairs")
"""`pipeline.transfer.IndexConfig.merge` choices (listed here so that `--help` imports no SciPy)."""
TASK_IDS = (
    "mc2d-standard", "mc2d-nogoal", "mc2d-highpower", "mc3d",
    "gym-mountaincar", "cartpole", "cartpole-long", "acrobot", "acrobot-light", "acrobot-angles",
)  # fmt: skip
"""The ids of `pipeline.tasks.SPECS`, listed so that `--help` imports no Gymnasium (a test compares)."""
TASK_HELP = "a built-in task id (timbrel tasks) or a task file FILE.toml (docs/tasks.md)"


def task(text: str) -> str:
    """An argparse type: a built-in task id (`TASK_IDS`) or the path of a task file (ending in .toml);
    a file is read where the command resolves it (`pipeline.tasks.get_spec`), one line for a bad key."""
    if text.lower().endswith(".toml"):
        return str(file_path(text))
    if text not in TASK_IDS:
        raise argparse.ArgumentTypeError(
            f"unknown task {text!r}; choose one of {', '.join(TASK_IDS)}, or pass a task file FILE.toml"
        )
    return text


AGENT_NAMES = ("bang-bang", "fitted-rmax", "random", "sarsa")
"""The names in `pipeline.agents.AGENTS`, listed so that `--help` imports no numba (a test compares)."""


def add_merge(p: argparse.ArgumentParser, default: str | None) -> None:
    """`--merge`: how TIMBREL interleaves the mapping's alternatives of χ_S."""
    p.add_argument(
        "--merge", choices=MERGES, default=default,
        help="TIMBREL: how source instances of the mapping's state-variable alternatives are interleaved: "
        "pairs (the paper's: the nearest of each alternative, then the second of each, ...; added one by "
        "one), nearest (every alternative's candidates by distance) or whole-pairs (the order of pairs, "
        "added a whole pair at a time)"
        + (f" (default: {default})" if default else " (default: pairs); results differ: use a new --out"),
    )  # fmt: skip


def add_learn(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel learn`."""
    p = sub.add_parser(
        "learn",
        help="run one trial of Fitted R-MAX on a task and write a per-episode table and a curve",
        description="Run one learning trial. The output folder gets episodes.parquet (episode, steps, "
        "return, goal, wall seconds, fraction of (x, a) known, planning backups, source statistics), "
        "config.json, task.json and curve.png.",
    )
    p.add_argument("--task", type=task, default="mc3d", help=f"{TASK_HELP} (default: mc3d)")
    p.add_argument("--episodes", type=count(1), default=200, help="number of episodes (default: 200)")
    p.add_argument("--seed", type=count(0), default=0, help="seed of the start perturbation (default: 0)")
    p.add_argument("--out", type=folder_path, required=True, help="output folder, e.g. runs/mc3d-s0")
    again = p.add_mutually_exclusive_group()
    again.add_argument(
        "--resume", action="store_true",
        help="continue the run in --out (killed, interrupted or shorter) from its last checkpoint",
    )  # fmt: skip
    again.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    p.add_argument(
        "--checkpoint-seconds", type=seconds, default=120.0,
        help="pickle the agent and task this often, for --resume (default: 120; 0: never, --resume "
        "restarts)",
    )  # fmt: skip
    p.add_argument(
        "--preset",
        help="Fitted R-MAX preset: paper (mc3d default), mc2d (2D default), original (the C++ defaults)",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field, e.g. --set breadth=0.3 (repeatable); with --source, "
        "--set transfer_guard=none turns the negative-transfer guard off (the paper's TIMBREL)",
    )  # fmt: skip
    p.add_argument(
        "--trials", type=count(1), default=None,
        help="run seeds 0..N-1 into OUT/seed-K and print the paper's summary figures (default: one trial)",
    )  # fmt: skip
    p.add_argument(
        "--record",
        type=folder_path,
        metavar="DIR",
        help="also write every observed instance as a dataset (Parquet + MCAP) in DIR "
        "(with --trials: DIR/seed-K)",
    )
    p.add_argument(
        "--source",
        type=path,
        metavar="DIR",
        action="append",
        help="TIMBREL: a recorded source-task dataset (timbrel record); its translated instances fill in "
        "the models of (x, a) that the target's own data cannot yet estimate. minari:NAME imports a Minari "
        "dataset into OUT/minari-source first (see timbrel import). Repeat it for several sources at once "
        "(each through its built-in mapping; --set transfer_guard=relevance weighs each by how well it "
        "agrees with the target's own data, docs/guard.md)",
    )
    p.add_argument(
        "--mapping",
        type=mapping_file,
        metavar="FILE|auto",
        help="inter-task mapping TOML for --source (default: the built-in mapping for the two tasks); auto: "
        "learn alone for --mapping-episodes episodes, rank every candidate mapping on them (as `timbrel "
        "mapping search` does), then transfer through the chosen one; OUT gets mapping-search.json (the "
        "ranked table) and mapping.toml (the chosen mapping). A mapping file called auto: ./auto",
    )
    p.add_argument(
        "--mapping-episodes", type=count(1), metavar="N",
        help="with --mapping auto: episodes learnt alone before the search, counted as the run's first "
        "episodes (default: 1)",
    )  # fmt: skip
    add_merge(p, default="pairs")
    p.add_argument("--agent", default="fitted-rmax", help="agent name (default: fitted-rmax)")
    add_quiet(p)
    p.add_argument(
        "--rerun", type=file_path, metavar="FILE.rrd",
        help="also log the run to a rerun recording (overwritten; with --trials: FILE-seed-K.rrd); "
        "open it with `timbrel replay FILE.rrd`",
    )  # fmt: skip
    return p


def add_replay(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel replay`."""
    p = sub.add_parser(
        "replay",
        help="turn a dataset into a rerun recording, or open a recording in the rerun viewer",
        description="`timbrel replay DATASET_DIR --out FILE.rrd` draws a recorded dataset's episodes into a "
        "rerun recording: for any task each state variable over time, the visited states in 2-D projections "
        "of pairs of variables, the action by name and the reward (a Mountain Car task: the car on its "
        "mountain and its state plane), with steps, return and success per episode. "
        "`timbrel replay FILE.rrd` opens a recording in the rerun viewer; `--web` serves the web viewer on "
        "localhost instead.",
    )
    p.add_argument("path", type=path, help="a dataset folder (with --out) or a .rrd recording")
    p.add_argument(
        "--out", type=file_path, metavar="FILE.rrd", help="write the dataset's recording here (overwritten)"
    )
    p.add_argument("--web", action="store_true", help="serve the web viewer on http://127.0.0.1:PORT")
    p.add_argument(
        "--port", type=port, default=9090, help="web viewer port; gRPC uses PORT+1 (default: 9090)"
    )
    add_quiet(p)
    p.add_argument(
        "--summary", action="store_true", help="print the recording's entities and counts, no viewer"
    )
    return p
