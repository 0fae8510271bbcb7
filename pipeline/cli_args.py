"""The arguments of each `timbrel` command (`cli.py` wires each to its handler).

Each `add_NAME(sub)` adds subcommand NAME to `sub` and returns its parser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pipeline


def new_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    """The top-level parser and its subcommand group."""
    parser = argparse.ArgumentParser(
        prog="timbrel",
        description="TIMBREL: transfer instances from a source task into Fitted R-MAX on a target task "
        "(Taylor, Jong & Stone, ECML 2008).",
    )
    parser.add_argument("--version", action="version", version=f"timbrel {pipeline.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    return parser, sub


def add_tasks(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel tasks`."""
    p = sub.add_parser("tasks", help="list the Mountain Car tasks, their variables, actions and physics")
    return p


def add_demo(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel demo`."""
    p = sub.add_parser(
        "demo",
        help="record a source task, transfer to the target, compare, plot and replay (a few minutes)",
        description="Record mc2d-standard with Fitted R-MAX, learn mc3d with and without TIMBREL on the same "
        "seeds, print a comparison table, save OUT/comparison.png and write OUT/timbrel.rrd.",
    )
    p.add_argument("--out", default="demo-out", help="output folder, overwritten (default: demo-out)")
    p.add_argument("--source-episodes", type=int, default=100, help="source episodes (default: 100)")
    p.add_argument("--target-episodes", type=int, default=30, help="target episodes per trial (default: 30)")
    p.add_argument("--trials", type=int, default=2, help="target trials per condition (default: 2)")
    p.add_argument("--seed", type=int, default=0, help="first seed; trials use SEED.. (default: 0)")
    p.add_argument("--no-rerun", action="store_true", help="do not write the rerun recording")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def add_bench(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel bench`."""
    p = sub.add_parser(
        "bench",
        help="measure speed against baselines run in the same process",
        description="Print a table of our speed next to a baseline measured in the same run, with the ratio.",
    )
    p.add_argument(
        "names", nargs="*", help="benchmarks to run (default: all): store, agent, transfer, replay"
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run, numbers not meaningful)")
    p.add_argument("--seed", type=int, default=0, help="seed of the benchmark runs (default: 0)")
    return p


MERGES = ("pairs", "nearest", "whole-pairs")
"""`pipeline.transfer.IndexConfig.merge` choices (listed here so that `--help` imports no SciPy)."""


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
    p.add_argument("--task", default="mc3d", help="task id (see `timbrel tasks`; default: mc3d)")
    p.add_argument("--episodes", type=int, default=200, help="number of episodes (default: 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start perturbation (default: 0)")
    p.add_argument("--out", required=True, help="output folder, e.g. runs/mc3d-s0")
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
        "--trials", type=int, default=0,
        help="run seeds 0..N-1 into OUT/seed-K and print the paper's summary figures (default: one trial)",
    )  # fmt: skip
    p.add_argument(
        "--record",
        metavar="DIR",
        help="also write every observed instance as a dataset (Parquet + MCAP) in DIR "
        "(with --trials: DIR/seed-K)",
    )
    p.add_argument(
        "--source",
        metavar="DIR",
        help="TIMBREL: a recorded source-task dataset (timbrel record); its translated instances fill in "
        "the models of (x, a) that the target's own data cannot yet estimate",
    )
    p.add_argument(
        "--mapping",
        metavar="FILE",
        help="inter-task mapping TOML for --source (default: the built-in mapping for the two tasks)",
    )
    add_merge(p, default="pairs")
    p.add_argument("--agent", default="fitted-rmax", help="agent name (default: fitted-rmax)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--rerun", metavar="FILE.rrd",
        help="also log the run to a rerun recording (overwritten; with --trials: FILE-seed-K.rrd); "
        "open it with `timbrel replay FILE.rrd`",
    )  # fmt: skip
    return p


def add_replay(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel replay`."""
    p = sub.add_parser(
        "replay",
        help="turn a dataset into a rerun recording, or open a recording in the rerun viewer",
        description="`timbrel replay DATASET_DIR --out FILE.rrd` draws a recorded dataset's episodes "
        "(the car on the mountain, its trajectory and actions, steps and return per episode) into a rerun "
        "recording. "
        "`timbrel replay FILE.rrd` opens a recording in the rerun viewer; `--web` serves the web viewer on "
        "localhost instead.",
    )
    p.add_argument("path", help="a dataset folder (with --out) or a .rrd recording")
    p.add_argument("--out", metavar="FILE.rrd", help="write the dataset's recording here (overwritten)")
    p.add_argument("--web", action="store_true", help="serve the web viewer on http://127.0.0.1:PORT")
    p.add_argument("--port", type=int, default=9090, help="web viewer port; gRPC uses PORT+1 (default: 9090)")
    p.add_argument(
        "--summary", action="store_true", help="print the recording's entities and counts, no viewer"
    )
    return p


def add_experiment(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel experiment`."""
    p = sub.add_parser(
        "experiment",
        help="reproduce a figure of the paper: resumable trials, plot, t-tests, report.md",
        description="Run the paper's experiments (Section 6) as sets of independent trials, then write "
        "per-episode tables, curves.png, ttests.csv, success.csv, wall_time.csv and report.md to OUT/NAME/. "
        "Rerunning the same command resumes: finished trials are never run again. "
        "fig3: Fitted R-MAX vs Sarsa on mc3d; fig4a: no transfer vs TIMBREL from 100 mc2d-standard "
        "episodes; fig5a: sources of 5, 10, 20, 100 episodes; fig5b: sources mc2d-nogoal and "
        "mc2d-highpower; all: the four; guard: the negative-transfer guard against no transfer and the "
        "paper's TIMBREL (issue #21, docs/guard.md); smoke: a small check of the machinery (random, "
        "bang-bang, Sarsa). The figures run the paper's TIMBREL (transfer_guard=none); --set "
        "transfer_guard=on runs them with the guard.",
    )
    p.add_argument("name", help="fig3, fig4a, fig5a, fig5b, all, guard, or smoke")
    p.add_argument("--trials", type=int, default=None, help="trials per condition (default: the paper's 12)")
    p.add_argument(
        "--episodes", type=int, default=None,
        help="episodes per trial for every condition (default: the paper's: 1000; Sarsa in fig3: 20000)",
    )  # fmt: skip
    p.add_argument(
        "--workers", type=int, default=2, help="trials run at once (default: 2; 1: in this process)"
    )
    p.add_argument(
        "--backend", choices=["local", "ray"], default="local",
        help="local: worker processes on this machine (default); ray: Ray tasks (pip install 'timbrel[ray]')",
    )  # fmt: skip
    p.add_argument("--address", default=None, help="with --backend ray: an existing cluster (e.g. auto)")
    p.add_argument("--out", default="datasets/results", help="results folder (default: datasets/results)")
    p.add_argument("--seed", type=int, default=0, help="trial k uses seed SEED + k (default: 0)")
    p.add_argument(
        "--only", action="append", metavar="CONDITION",
        help="run only this condition (its label or folder name, e.g. sarsa); repeatable; the report "
        "still lists every condition",
    )  # fmt: skip
    p.add_argument(
        "--checkpoint-seconds", type=float, default=120.0,
        help="pickle each running trial's agent and task this often, so a rerun continues it after a kill "
        "(default: 120; 0: never, a killed trial restarts)",
    )  # fmt: skip
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field in every target Fitted R-MAX condition, e.g. "
        "--set breadth=0.3 (repeatable; sources keep their defaults); results differ: use a new --out",
    )  # fmt: skip
    add_merge(p, default=None)
    return p


def add_record(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel record`."""
    from pipeline.agents import AGENTS  # here: the agents pull in numba, which other commands need not
    from pipeline.tasks import SPECS

    p = sub.add_parser(
        "record",
        help="run an agent on a task and record its tuples as a dataset",
        description="Run an agent on a task and write every (s, a, r, s') tuple to a dataset folder: "
        "manifest.json, tuples.parquet and tuples.mcap. Every finished episode is flushed, so a crash "
        "loses at most the episode in progress (recover with timbrel verify --repair).",
    )
    p.add_argument(
        "--task", default="mc2d-standard", choices=list(SPECS), help="task id (default: mc2d-standard)"
    )
    p.add_argument("--agent", default="random", help=f"agent: {', '.join(sorted(AGENTS))} (default: random)")
    p.add_argument("--episodes", type=int, default=100, help="episodes to record (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trial: task and agent (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to create")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--append", action="store_true", help="add episodes to the dataset in --out")
    mode.add_argument("--overwrite", action="store_true", help="replace the dataset in --out")
    p.add_argument("--format", choices=["parquet", "mcap", "both"], default="both", help="(default: both)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--rerun", type=Path, metavar="FILE.rrd",
        help="also log the run to a rerun recording (overwritten); open it with `timbrel replay FILE.rrd`",
    )  # fmt: skip
    return p


def add_inspect(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel inspect`."""
    p = sub.add_parser("inspect", help="summarize a dataset; --plot draws its state-space coverage")
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="write a coverage plot (states by action)")
    return p


def add_convert(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel convert`."""
    p = sub.add_parser("convert", help="rebuild one format of a dataset from the other")
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--to", choices=["parquet", "mcap"], required=True, help="format to (re)build")
    return p


def add_verify(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel verify`."""
    p = sub.add_parser(
        "verify",
        help="check a dataset's checksums, formats and episodes; --repair recovers a crashed one",
        description="Check the manifest, each file's SHA-256, the columns and types, that next_state of "
        "step t equals state of step t+1, that episode lengths match the manifest and that all formats "
        "agree. --repair first rebuilds every format from the best surviving copy (e.g. after kill -9).",
    )
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--repair", action="store_true", help="recover every finished episode, then verify")
    return p
