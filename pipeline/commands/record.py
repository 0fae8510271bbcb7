"""`timbrel record`: run an agent on a task and record every transition into a dataset.

timbrel record --task mc2d-standard --agent random --episodes 100 --seed 0 --out datasets/random-mc2d
"""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.checks import check_count
from pipeline.commands.rerun_hook import check_rerun_path, rerun_hooks
from pipeline.experiments.sources import recording
from pipeline.store.manifest import Manifest, read_manifest
from pipeline.store.writer import FORMATS, Mode


@dataclass(frozen=True)
class RecordConfig:
    """What to record and where."""

    out: Path
    """Dataset folder to create (or to append to)."""
    task: str = "mc2d-standard"
    """Task id (see `timbrel tasks`)."""
    agent: str = "random"
    """Agent name from `pipeline.agents.AGENTS`."""
    episodes: int = 100
    """Number of episodes to record."""
    seed: int = 0
    """Seed of the trial: task initialization and agent."""
    mode: Mode = "new"
    """`new` refuses a folder holding a dataset; `append` adds episodes; `overwrite` replaces it."""
    formats: tuple[str, ...] = FORMATS
    """Formats to write."""
    progress: bool = True
    """Show a progress bar."""
    options: dict[str, object] = field(default_factory=dict)
    """Agent options (its config fields by name)."""
    rerun: Path | None = None
    """Also log the run to this rerun recording (`.rrd`, overwritten; `replay`); None: don't."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "rerun", check_rerun_path(self.rerun))
        check_count("--episodes", self.episodes, 1)
        check_count("--seed", self.seed, 0)


class RecordInterrupted(Exception):
    """The run stopped before its last episode; the finished ones wait in the journals."""


def record(cfg: RecordConfig) -> Manifest:
    """Run the trial and write the dataset; returns the final manifest."""
    spec = tasks.get_spec(cfg.task)
    agent = make_agent(cfg.agent, spec, cfg.seed, cfg.options or None)
    with ExitStack() as stack:
        hooks = rerun_hooks(stack, cfg.rerun, spec, agent, cfg.agent, cfg.seed)
        episodes = stack.enter_context(
            recording(
                cfg.out, cfg.task, cfg.agent, agent, cfg.episodes, cfg.seed,
                mode=cfg.mode, formats=cfg.formats, hooks=hooks,
            )
        )  # fmt: skip
        bar = tqdm(total=cfg.episodes, unit="episode", disable=not cfg.progress, desc=f"record {cfg.task}")
        try:
            for result in episodes:
                bar.update()
                bar.set_postfix(steps=result.steps, goal=result.success)
        except KeyboardInterrupt:
            raise RecordInterrupted(
                f"recording interrupted: {cfg.out} is marked incomplete; run timbrel verify --repair "
                f"{cfg.out} to keep its finished episodes"
            ) from None
        finally:
            bar.close()
    return read_manifest(cfg.out)
