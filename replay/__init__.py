"""Replay of timbrel runs and datasets in the rerun viewer (built on `pipeline`).

    timbrel replay DATASET_DIR --out run.rrd   # a recorded dataset -> a recording
    timbrel replay run.rrd                     # open it in the rerun viewer
    timbrel replay run.rrd --web               # serve the web viewer on localhost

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
