"""`timbrel demo`: the main job in a few minutes.

For now it rolls the energy-pumping bang-bang policy out on every task and
prints the steps to the goal; later stages turn it into record-then-transfer.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline import tasks
from pipeline.agents.simple import BangBangAgent
from pipeline.experiments.runner import run_episode


@dataclass
class DemoConfig:
    seed: int = 0
    """Seed of every task's start perturbation."""


def main(cfg: DemoConfig) -> list[tuple[str, int, bool]]:
    """Roll out the bang-bang policy once per task; print and return (task, steps, goal)."""
    rows = []
    print(f"{'task':<16} {'steps':>6}  goal")
    for task_id, spec in tasks.SPECS.items():
        env = tasks.make(task_id, seed=cfg.seed)
        result = run_episode(env, BangBangAgent(spec), 0, seed=cfg.seed)
        rows.append((task_id, result.steps, result.goal))
        print(f"{task_id:<16} {result.steps:>6}  {'reached' if result.goal else 'not reached'}")
    return rows
