"""`RerunLogger`: a runner hook that writes a run to a `.rrd` file, one bulk batch per episode.

    from replay import open_logger
    with open_logger("run.rrd", task) as logger:
        for result in run_trial(env, agent, episodes, seed, hooks=[logger]):
            ...

`on_transition` only appends to lists; `on_episode_end` turns the episode into
arrays; finished episodes are sent with `send_columns`, one call per entity for
a batch of episodes (`LoggerConfig.batch_steps`), so logging does not dominate
the run.
What is drawn is the task's view (`replay.views.view_for`): the Mountain Car
scenes for that family, the generic view (`replay.generic`) for any other task.
An agent with a `value_snapshot()` method (`replay.snapshot`) also gets its
value function drawn once per episode.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import rerun as rr

from pipeline.core import files
from pipeline.core.agent import Transition
from pipeline.core.loop import EpisodeResult
from pipeline.tasks.spec import TaskSpec
from replay.checksum import forget_checksum, write_checksum
from replay.snapshot import ValueSnapshot, check_snapshot
from replay.timeline import EpisodeLog, Episodes
from replay.views import view_for


@dataclass(frozen=True)
class LoggerConfig:
    """How a run is drawn."""

    plane_size: int = 100
    """Pixels per side of the state-plane images (value function, status maps)."""
    snapshot_every: int = 1
    """Draw the agent's value snapshot every this many episodes (1: every episode)."""
    application_id: str = "timbrel"
    """Rerun application id: the viewer groups recordings by it."""
    description: str = ""
    """Markdown shown under `run/info` (agent, parameters, command line)."""
    batch_steps: int = 5000
    """Send finished episodes once they hold this many steps (and at close); 1: after every episode."""

    def __post_init__(self) -> None:
        if self.plane_size < 2:
            raise ValueError(f"plane_size must be >= 2, got {self.plane_size}")
        if self.snapshot_every < 1:
            raise ValueError(f"snapshot_every must be >= 1, got {self.snapshot_every}")
        if self.batch_steps < 1:
            raise ValueError(f"batch_steps must be >= 1, got {self.batch_steps}")


def _episode_log(
    task: TaskSpec, transitions: list[Transition], episode: int, first_step: int, stats: dict[str, float]
) -> EpisodeLog:
    """One episode's transitions (at least one) as arrays."""
    last = transitions[-1]
    return EpisodeLog(
        episode=episode,
        first_step=first_step,
        states=np.array([t.state for t in transitions], dtype=np.float64),
        actions=np.array([t.action for t in transitions], dtype=np.int64),
        rewards=np.array([t.reward for t in transitions], dtype=np.float64),
        final_state=np.asarray(last.next_state, dtype=np.float64),
        success=task.succeeded(last.terminated, last.truncated),
        stats=stats,
    )


class RerunLogger:
    """Writes a run (or a dataset's episodes) to one `.rrd` file; a `RunHook` and a context manager."""

    def __init__(
        self, path: str | Path, task: TaskSpec, config: LoggerConfig | None = None, value_views: bool = False
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"rerun recording {self.path}: the file name must end in .rrd")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"rerun recording {self.path}: folder {self.path.parent} does not exist")
        found = files.special_kind(self.path)
        if found:  # opening a FIFO for writing blocks until a reader comes
            raise ValueError(
                f"rerun recording {self.path}: {found}, not a file; write the recording elsewhere"
            )
        forget_checksum(self.path)
        self.path.open("wb").close()  # an OSError naming the path (rerun's own is a bare RuntimeError)
        self.task = task
        self.config = config or LoggerConfig()
        self.view = view_for(task, self.config.plane_size)
        """What draws the task: the Mountain Car scenes or the generic view (`replay.views`)."""
        self.episodes = 0
        """Episodes written so far."""
        self.steps = 0
        """Transitions written so far (the next global step)."""
        self._transitions: list[Transition] = []
        """The episode in progress: one append per step, nothing else."""
        self._finished: list[EpisodeLog] = []
        self._finished_steps = 0
        self._episode: int | None = None
        self._closed = False
        self.rec = rr.RecordingStream(self.config.application_id, recording_id=uuid.uuid4())
        self.rec.save(self.path, default_blueprint=self.view.blueprint(value_views))
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self._log_static()

    def _log_static(self) -> None:
        self.rec.send_recording_name(f"{self.task.id}: {self.path.stem}")
        self.view.log_static(self.rec, self.config.description)

    # --- the runner's hook protocol ---------------------------------------
    def on_transition(self, episode: int, step: int, transition: Transition) -> None:
        self._episode = episode
        self._transitions.append(transition)

    def on_episode_end(self, result: EpisodeResult, agent: Any) -> None:
        transitions, self._transitions = self._transitions, []
        if transitions:
            ep = _episode_log(self.task, transitions, result.episode, self.steps, dict(result.stats))
            self.log_episode(ep, self._snapshot(agent, result.episode))

    def _snapshot(self, agent: Any, episode: int) -> ValueSnapshot | None:
        provider = getattr(agent, "value_snapshot", None)
        if provider is None or episode % self.config.snapshot_every:
            return None
        snap: ValueSnapshot = provider()
        check_snapshot(self.task, snap)
        return snap

    # --- writing ----------------------------------------------------------
    def log_episode(self, ep: EpisodeLog, snapshot: ValueSnapshot | None = None) -> None:
        """Write one whole episode (and the value snapshot taken at its end, if any).

        The episode's motion waits with the other finished episodes until they
        hold `batch_steps` steps, then all go in one bulk call per entity.
        """
        if self._closed:
            raise RuntimeError(f"rerun recording {self.path} is closed")
        if snapshot is not None:
            self.view.add_snapshot(self.rec, snapshot, ep)
        self._finished.append(ep)
        self._finished_steps += ep.steps
        self.episodes += 1
        self.steps = max(self.steps, ep.first_step + ep.steps)
        if self._finished_steps >= self.config.batch_steps:
            self.flush()

    def flush(self) -> None:
        """Send the finished episodes that wait for their batch."""
        self.view.send(self.rec, Episodes(self._finished))
        self._finished, self._finished_steps = [], 0

    def close(self) -> None:
        """Write any unfinished episode, flush and finalize the file; idempotent."""
        if self._closed:
            return
        if self._episode is not None and self._transitions:
            self.log_episode(_episode_log(self.task, self._transitions, self._episode, self.steps, {}))
            self._transitions = []
        self.flush()
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()
        if not self.path.is_file():
            raise RuntimeError(
                f"rerun recording {self.path} was not written: "
                "is rerun disabled (environment variable RERUN=off)?"
            )
        write_checksum(self.path)

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_logger(
    path: str | Path, task: TaskSpec, config: LoggerConfig | None = None, agent: object | None = None
) -> RerunLogger:
    """A `RerunLogger` writing to `path` (a `.rrd` file, overwritten); use it as a context manager.

    Pass the `agent` to lay out the value-function views when it has
    `value_snapshot()`; the snapshots are drawn whenever the agent has one.
    """
    return RerunLogger(path, task, config, value_views=callable(getattr(agent, "value_snapshot", None)))
