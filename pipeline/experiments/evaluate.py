"""Run a finished run's learnt policy with learning off: the Python side of `timbrel evaluate`.

    from pipeline.experiments.evaluate import evaluate
    done = evaluate("runs/mc3d-s0", episodes=10, seed=0)
    done.summary()          # mean return, successes by the task's rule
    done.columns            # the per-episode table (`table.py`), as `timbrel evaluate` writes it

The run folder is a finished `timbrel learn` run: its `task.json` says the
task (any `TaskSpec`, made through `pipeline.tasks`), its `agent.pkl` is the
agent as the run left it (`saved_agent.py`). The agent is frozen
(`pipeline.core.agent.freeze`): it acts greedily on what it has learnt and
learns nothing, so N episodes change neither its model nor its values.
Episode i starts from `reset(seed=SEED + i)`: a greedy policy from one start
plays the same episode every time (a Mountain Car trial draws its start
perturbation at its seeded reset only), so N episodes are N starts, and the
same seed gives the same episodes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline import tasks
from pipeline.core import files
from pipeline.core.agent import Agent, freeze
from pipeline.core.loop import EpisodeResult, RunHook, run_episode
from pipeline.experiments.saved_agent import AGENT, SavedAgent, load_agent
from pipeline.experiments.table import Columns, append, empty_columns, read_table
from pipeline.tasks.spec import TaskSpec, check_spec

TABLE = "episodes.parquet"
CHECKPOINT = "episodes.ckpt.pkl"


@dataclass(frozen=True)
class Evaluation:
    """A learnt policy's episodes with learning off."""

    run: Path
    task: TaskSpec
    agent: str
    """The agent's name."""
    learnt_episodes: int
    """Episodes the agent learnt from."""
    seed: int
    """Episode i started from `reset(seed=seed + i)`."""
    results: list[EpisodeResult]

    @property
    def columns(self) -> Columns:
        """The per-episode table (`table.py`): statistics none (a frozen policy reports nothing)."""
        columns = empty_columns()
        for result in self.results:
            append(columns, result)
        return columns

    def summary(self) -> dict[str, Any]:
        """The figures of the evaluation, JSON-safe."""
        returns = [r.ret for r in self.results]
        return {
            "run": str(self.run),
            "task": self.task.id,
            "agent": self.agent,
            "learnt episodes": self.learnt_episodes,
            "seed": self.seed,
            "seeds": f"{self.seed}..{self.seed + len(self.results) - 1}",
            "episodes": len(self.results),
            "mean return": sum(returns) / len(returns),
            "min return": min(returns),
            "max return": max(returns),
            "mean steps": sum(r.steps for r in self.results) / len(self.results),
            "successes": sum(r.success for r in self.results),
            "success rule": self.task.success,
        }

    def line(self) -> str:
        """The one-line summary `timbrel evaluate` prints."""
        s = self.summary()
        rule = "terminated" if self.task.success == "terminated" else "lasted to the step limit"
        n, seed = s["episodes"], s["seed"]
        seeds = f"seed {seed}" if n == 1 else f"seeds {seed}-{seed + n - 1}"
        return (
            f"{s['agent']} on {s['task']} after {_episodes(s['learnt episodes'])}, learning off, {seeds}: "
            f"{_episodes(n)}, mean return {s['mean return']:.2f} (min {s['min return']:g}, "
            f"max {s['max return']:g}), mean steps {s['mean steps']:.1f}, "
            f"{s['successes']}/{n} successes (episode {rule})"
        )


def _episodes(n: int) -> str:
    return f"{n} episode" + ("" if n == 1 else "s")


def check_run(run: Path) -> tuple[TaskSpec, SavedAgent]:
    """The task and the saved agent of the finished run in `run`, or a one-line `ValueError` saying what
    to do: a folder that holds no run, holds trials, an unfinished run, a run without a saved agent."""
    if not run.is_dir():
        what = "no such folder" if not run.exists() else "not a folder"
        raise ValueError(f"{run}: {what}; pass the --out folder of a timbrel learn run")
    config, task_file = run / "config.json", run / "task.json"
    if not config.is_file() or not task_file.is_file():
        trials = sorted(p.name for p in run.glob("seed-*") if (p / "config.json").is_file())
        if trials:
            raise ValueError(
                f"{run} holds {len(trials)} trials: evaluate one of them, e.g. {run / trials[0]}"
            )
        raise ValueError(
            f"{run}: not a timbrel learn run folder (no config.json and task.json); pass the --out folder "
            "of a timbrel learn run"
        )
    try:
        planned = int(files.loads_json(config.read_text(), "JSON")["learn"]["episodes"])
        spec = TaskSpec.from_json(task_file.read_text())
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{run}: not a timbrel learn run folder ({exc})") from None
    bad = check_spec(spec)
    if bad:
        raise ValueError(f"{task_file}: {bad}")
    done = len(read_table(run / TABLE)["episode"]) if (run / TABLE).is_file() else 0
    if (run / CHECKPOINT).exists() or done < planned:
        raise ValueError(
            f"{run}: an unfinished run ({done} of {planned} episodes): finish it first with its timbrel "
            "learn command and --resume"
        )
    if not (run / AGENT).is_file():
        raise ValueError(
            f"{run}: no saved agent ({AGENT}; runs finished before timbrel evaluate existed saved none): run "
            "its timbrel learn command again with --overwrite"
        )
    saved = load_agent(run / AGENT)
    if saved.task != spec.to_dict():
        raise ValueError(
            f"{task_file}: not the task the saved agent learnt ({saved.task.get('id')}); the run folder was "
            "changed: run its timbrel learn command again with --overwrite"
        )
    return spec, saved


def evaluate(
    run: str | os.PathLike[str], episodes: int = 10, seed: int = 0, hooks: Sequence[RunHook] = ()
) -> Evaluation:
    """Run the greedy policy of the finished run in `run` for `episodes` episodes, learning off.

    Nothing is written; `hooks` (e.g. a recorder) see every transition and episode end.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a whole number >= 1, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a whole number >= 0, got {seed!r}")
    folder = Path(run)
    spec, saved = check_run(folder)
    policy: Agent = freeze(saved.agent)
    env = tasks.make(tasks.resolve(spec), seed=seed)
    try:
        found = [run_episode(env, policy, i, hooks, seed=seed + i) for i in range(episodes)]
    finally:
        env.close()
    return Evaluation(folder, spec, saved.agent.name, saved.episodes, seed, found)
