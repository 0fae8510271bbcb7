"""The parser of `timbrel mapping` (search, study): inter-task mappings found from data."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.cli.args import TASK_HELP, count, file_path, folder_path, task


def add_mapping(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel mapping search`."""
    p = sub.add_parser(
        "mapping",
        help="find an inter-task mapping from data (mapping search)",
        description="Inter-task mappings found from data.",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    s = verbs.add_parser(
        "search",
        help="rank candidate mappings by how well the translated source predicts the target's own data",
        description="Translate the source dataset through every candidate mapping (each target variable "
        "from a source variable of the same range, or held; each target action from a source action), "
        "predict each of the target's own transitions from the translated source instances with Fitted "
        "R-MAX's averager, and rank the candidates by the prediction error (change of state, reward, "
        "termination, in units of the target's own changes). Prints the ranked table and writes the best "
        "as a mapping file for `timbrel learn --mapping`. See docs/mappings.md.",
    )
    s.add_argument(
        "source", type=folder_path, metavar="SOURCE", help="source dataset folder (timbrel record)"
    )
    s.add_argument("--target", type=task, required=True, help=f"target task: {TASK_HELP}")
    data = s.add_mutually_exclusive_group()
    data.add_argument(
        "--target-data", type=folder_path, metavar="DIR",
        help="a dataset of the target's own instances (default: run Fitted R-MAX alone on the target)",
    )  # fmt: skip
    data.add_argument(
        "--episodes", type=count(1), default=1,
        help="episodes of Fitted R-MAX alone on the target, without --target-data (default: 1)",
    )  # fmt: skip
    s.add_argument("--seed", type=count(0), default=0, help="seed of that run (default: 0)")
    s.add_argument(
        "--preset", help="Fitted R-MAX preset of the averager and the run alone (default: the task's)"
    )
    s.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field, e.g. --set breadth=0.3 (repeatable)",
    )  # fmt: skip
    s.add_argument(
        "--keep-within", type=float, default=0.25, metavar="SHARE",
        help="also keep alternatives explaining at least 1 - SHARE of what the best explains (default: 0.25)",
    )  # fmt: skip
    s.add_argument("--top", type=count(1), default=10, help="rows of the table (default: 10)")
    s.add_argument("--out", type=file_path, metavar="FILE.toml", help="write the best mapping here")
    s.add_argument("--json", action="store_true", help="print the whole ranking as JSON")
    st = verbs.add_parser(
        "study",
        help="how often the search ranks the right mapping first, seed by seed (docs/mappings.md)",
        description="For each studied task pair and seed 0..SEEDS-1: record a 100-episode Fitted R-MAX "
        "source, run Fitted R-MAX alone on the target, and search from its first 1, 2 and 5 episodes. "
        "Resumable: each pair and seed is one JSON file in --out, skipped once written. Then writes "
        "--out/report.md.",
    )
    st.add_argument("--out", type=folder_path, default=Path("datasets/results/mappings"),
                    help="results folder (default: datasets/results/mappings)")  # fmt: skip
    st.add_argument("--seeds", type=count(1), default=12, help="seeds per pair (default: 12)")
    st.add_argument("--workers", type=count(1), default=1, help="processes, at most 2 (default: 1)")
    st.add_argument("--report", action="store_true", help="only regenerate report.md from the files there")
    return p
