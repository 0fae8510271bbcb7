"""The body of `timbrel tasks`: a table of the built-in tasks, or one task file checked and printed."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # `timbrel --help` imports neither NumPy nor Gymnasium
    from pipeline.tasks.spec import TaskSpec

RULES = {
    "terminated": "terminated: the episode ends at its goal",
    "truncated": "truncated: the episode lasts to the step limit",
}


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


def _pairs(pairs: tuple[tuple[str, object], ...]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in pairs) or "-"


def details(spec: TaskSpec) -> list[str]:
    """Every fact of a spec, one per line (what `timbrel tasks FILE.toml` prints)."""
    low, high = spec.reward_range
    family = (
        f"{spec.family} (the family recomputes what its environment derives from the attributes)"
        if spec.family
        else "- (an environment of your own: it must recompute what it derives from the attributes itself)"
    )
    lines = [
        f"id           {spec.id}",
        f"env          {spec.gym_id}",
        f"description  {spec.description or '-'}",
        f"steps        {spec.max_episode_steps} (step limit)",
        f"reward       [{low:g}, {high:g}] per step",
        f"discount     {spec.discount:g}",
        f"success      {RULES[spec.success]}",
        f"goal         {' and '.join(f'{n} >= {t:g}' for n, t in spec.goal) if spec.goal else '-'}",
        f"family       {family}",
        f"make         {_pairs(spec.make_kwargs)}",
        f"attributes   {_pairs(spec.attributes)}",
    ]
    for i, v in enumerate(spec.variables):
        period = f", period {v.period:g}" if v.period is not None else ""
        unit = f" {v.unit}" if v.unit else ""
        lines.append(
            f"{'variables' if i == 0 else '':<12} {i}: {v.name} [{v.low:g}, {v.high:g}]{unit}{period}"
        )
    lines.append(f"actions      {', '.join(f'{i}: {a}' for i, a in enumerate(spec.action_names))}")
    return lines


def cmd_tasks(args: argparse.Namespace) -> int:
    from pipeline import tasks

    if getattr(args, "file", None) is not None:
        spec = tasks.load(args.file)
        print(f"{args.file}: a valid task file")
        print("\n".join(details(spec)))
        return 0
    print(
        f"{'task':<16} {'gymnasium id':<36} {'steps':>5} {'reward':>8} {'gamma':>5} {'success':<10} "
        f"{'goal':<16} {'variables':<36} actions"
    )
    for spec in tasks.SPECS.values():
        print(describe(spec))
    return 0
