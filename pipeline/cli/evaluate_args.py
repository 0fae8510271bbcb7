"""The arguments of `timbrel evaluate` (wired to `pipeline.commands.evaluate.cmd_evaluate`)."""

from __future__ import annotations

import argparse

from pipeline.cli.args import count, folder_path


def add_evaluate(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """`timbrel evaluate`."""
    p = sub.add_parser(
        "evaluate",
        help="run a finished learn run's greedy policy with learning off and write its own episode table",
        description="Run the agent a finished `timbrel learn` run saved at its end (RUN/agent.pkl) on the "
        "run's task (RUN/task.json) for N episodes, acting greedily on what it learnt and learning nothing "
        "(Fitted R-MAX: its current model and values, no new instances, no planning, no transfer guard; "
        "Sarsa: epsilon 0, no updates; fixed policies as they are). Episode i starts from the task's "
        "reset with seed SEED+i (a greedy policy from one start plays the same episode each time): the "
        "same seed gives the same episodes. Writes OUT/episodes.parquet (one row per episode: episode, "
        "steps, return, success, seconds) and OUT/evaluation.json, and prints one line: "
        "mean return and successes by the task's rule. A run killed before its end, or finished before "
        "timbrel saved agents, has no agent.pkl: finish it with --resume, or run it again with --overwrite.",
    )
    p.add_argument(
        "run", type=folder_path, metavar="RUN", help="the --out folder of a finished timbrel learn run"
    )
    p.add_argument("--episodes", type=count(1), default=10, help="episodes to run (default: 10)")
    p.add_argument(
        "--seed",
        type=count(0),
        default=0,
        help="episode i starts from the task's reset with seed SEED+i (default: 0)",
    )
    p.add_argument(
        "--out", type=folder_path, metavar="DIR",
        help="output folder, replaced if it holds an earlier evaluation (default: RUN/evaluate-seed-SEED)",
    )  # fmt: skip
    return p
