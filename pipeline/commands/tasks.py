"""The body of `timbrel tasks`: a table of the built-in tasks, their variables, actions and rewards."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # `timbrel --help` imports neither NumPy nor Gymnasium
    from pipeline.tasks.spec import TaskSpec


def describe(spec: TaskSpec) -> str:
    """One row of the table."""
    goal = " and ".join(f"{n}>={t:g}" for n, t in spec.goal) if spec.goal else "-"
    variables = ", ".join(f"{v.name}[{v.low:g},{v.high:g}]" for v in spec.variables)
    low, high = spec.reward_range
    reward = f"{low:g}" if low == high else f"[{low:g},{high:g}]"
    return (
        f"{spec.id:<16} {spec.gym_id:<36} {spec.max_episode_steps:>5} {reward:>8} {spec.discount:>5g} "
        f"{spec.success:<10} {goal:<16} {variables:<36} {', '.join(spec.action_names)}"
    )


def cmd_tasks(args: argparse.Namespace) -> int:
    from pipeline.tasks import SPECS

    print(
        f"{'task':<16} {'gymnasium id':<36} {'steps':>5} {'reward':>8} {'gamma':>5} {'success':<10} "
        f"{'goal':<16} {'variables':<36} actions"
    )
    for spec in SPECS.values():
        print(describe(spec))
    return 0
