"""Replay of timbrel runs and datasets in the rerun viewer (built on `pipeline`).

    timbrel replay DATASET_DIR --out run.rrd   # a recorded dataset -> a recording
    timbrel replay run.rrd                     # open it in the rerun viewer
    timbrel replay run.rrd --web               # serve the web viewer on localhost

What a recording shows depends on the task (`replay.views.view_for`):

- a task of the `mountain-car` family gets the car on its mountain (`mountain/...`)
  and in its state plane (`plane/...`), with the value and status maps
  (`scene.py`, `episode.py`);
- every other task, built in or the user's own, gets the generic view
  (`generic.py`), read from its `TaskSpec` alone: `variables/<name>` each state
  variable over time, `projections/<u>/<v>` the visited states in 2-D
  projections (every pair for up to 4 variables, each consecutive pair beyond),
  coloured by the action taken, `action/...` the action by name (an annotation
  context), `reward`, and `value`, V at each visited state, where the agent
  reports a value snapshot (`snapshot.py`).

Both have `episode/steps`, `episode/return`, `episode/success`, the agent's
statistics (`agent/...`, `guard/...`) and `run/info` (`timeline.py`); see
docs/replay.md for every entity.

In code, `open_logger(path, task)` gives a runner hook that writes a run:
`run_trial(env, agent, episodes, seed, hooks=[logger])`. Nothing in `pipeline`
imports this package, so a run without a logger never loads rerun.
"""

from replay.logger import LoggerConfig, RerunLogger, open_logger
from replay.snapshot import HasValueSnapshot, Snapshot, ValueSnapshot
from replay.timeline import EpisodeLog

__all__ = [
    "EpisodeLog",
    "HasValueSnapshot",
    "LoggerConfig",
    "RerunLogger",
    "Snapshot",
    "ValueSnapshot",
    "open_logger",
]
