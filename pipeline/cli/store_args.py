"""The arguments of the dataset commands: record, inspect, convert, verify, export, import.

Each `add_NAME(sub)` adds subcommand NAME to `sub` and returns its parser (`pipeline.cli` wires it
to its body in `pipeline.commands.dataset`).
"""

from __future__ import annotations

import argparse

from pipeline.cli.args import AGENT_NAMES, TASK_HELP, add_quiet, count, file_path, folder_path, path, task


def add_record(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel record`."""
    p = sub.add_parser(
        "record",
        help="run an agent on a task and record its tuples as a dataset",
        description="Run an agent on a task and write every (s, a, r, s') tuple to a dataset folder: "
        "manifest.json, tuples.parquet and tuples.mcap. Every finished episode is flushed, so a crash "
        "loses at most the episode in progress (recover with timbrel verify --repair).",
    )
    p.add_argument("--task", type=task, default="mc2d-standard", help=f"{TASK_HELP} (default: mc2d-standard)")
    p.add_argument("--agent", default="random", help=f"agent: {', '.join(AGENT_NAMES)} (default: random)")
    p.add_argument("--episodes", type=count(1), default=100, help="episodes to record (default: 100)")
    p.add_argument("--seed", type=count(0), default=0, help="seed of the trial: task and agent (default: 0)")
    p.add_argument("--out", type=folder_path, required=True, help="dataset folder to create")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--append", action="store_true", help="add episodes to the dataset in --out")
    mode.add_argument("--overwrite", action="store_true", help="replace the dataset in --out")
    p.add_argument("--format", choices=["parquet", "mcap", "both"], default="both", help="(default: both)")
    add_quiet(p)
    p.add_argument(
        "--rerun", type=file_path, metavar="FILE.rrd",
        help="also log the run to a rerun recording (overwritten); open it with `timbrel replay FILE.rrd`",
    )  # fmt: skip
    return p


def add_inspect(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel inspect`."""
    p = sub.add_parser("inspect", help="summarize a dataset; --plot draws its state-space coverage")
    p.add_argument("dir", type=path, help="dataset folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--plot", type=file_path, metavar="FILE.png", help="write a coverage plot (states by action)"
    )
    return p


def add_convert(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel convert`."""
    p = sub.add_parser("convert", help="rebuild one format of a dataset from the other")
    p.add_argument("dir", type=path, help="dataset folder")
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
    p.add_argument("dir", type=path, help="dataset folder")
    p.add_argument("--repair", action="store_true", help="recover every finished episode, then verify")
    return p


# --- Minari interop (`timbrel export`, `timbrel import`) -------------------------------------------


def add_export(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel export`."""
    p = sub.add_parser(
        "export",
        help="write a dataset as a Minari dataset (pip install 'timbrel[minari]')",
        description="Write a verified dataset as a Minari dataset that minari.load_dataset(NAME) reads: one "
        "Minari episode per episode, the task's Box observation space and Discrete actions, terminations "
        "and truncations, the task's Gymnasium env spec, and the manifest under the metadata key timbrel. "
        "It goes under Minari's datasets root (MINARI_DATASETS_PATH, else ~/.minari/datasets) or --root.",
    )
    p.add_argument("dir", type=path, metavar="DATASET", help="dataset folder")
    p.add_argument("--to", choices=["minari"], required=True, help="target format: minari")
    p.add_argument(
        "--name",
        help="Minari dataset id [NAMESPACE/]NAME-vN (default: timbrel/FOLDER-v0, FOLDER the dataset's)",
    )
    p.add_argument("--root", type=folder_path, metavar="DIR", help="Minari datasets root to write under")
    p.add_argument("--overwrite", action="store_true", help="replace a Minari dataset of the same name")
    p.add_argument(
        "--data-format",
        choices=["hdf5", "arrow"],
        default="hdf5",
        help="Minari storage format (default: hdf5)",
    )
    return p


def add_import(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel import`."""

    p = sub.add_parser(
        "import",
        help="write a Minari dataset as a dataset folder, e.g. a TIMBREL source "
        "(pip install 'timbrel[minari]')",
        description="Write a Minari dataset as a dataset folder (manifest.json, tuples.parquet, "
        "tuples.mcap), one episode per Minari episode. The task is read from the dataset (timbrel "
        "metadata, or an env spec that is one of the timbrel/ Gymnasium ids) or given with --task; the "
        "observation space must be that task's Box and the action space Discrete with as many actions.",
    )
    p.add_argument(
        "source", metavar="minari:NAME", help="the Minari dataset, e.g. minari:timbrel/random-mc2d-v0"
    )
    p.add_argument("--out", type=folder_path, required=True, help="dataset folder to create")
    p.add_argument(
        "--task", type=task, help=f"task of the observations: {TASK_HELP} (default: read from the dataset)"
    )
    p.add_argument("--root", type=path, metavar="DIR", help="Minari datasets root to read from")
    p.add_argument("--overwrite", action="store_true", help="replace the dataset in --out")
    p.add_argument("--format", choices=["parquet", "mcap", "both"], default="both", help="(default: both)")
    return p
