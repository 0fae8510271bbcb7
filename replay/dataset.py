"""A recorded dataset turned into a recording after the fact, from the tuples alone, for any task.

    timbrel replay DATASET_DIR --out run.rrd

`tuples_to_recording(task, arrays, out)` is the whole conversion; it takes any
object with the store's tuple columns (`pipeline.store.TupleArrays`), so it does not depend on
how the dataset was stored. `dataset_to_recording(path, out)` opens a dataset
with `pipeline.store.open_dataset` (which checks it) and calls it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pipeline.store import TupleArrays, open_dataset
from pipeline.tasks.spec import TaskSpec
from replay.logger import LoggerConfig, open_logger
from replay.timeline import EpisodeLog


def check_arrays(task: TaskSpec, arrays: TupleArrays, where: str) -> None:
    """Raise a `ValueError` naming the column when `arrays` do not fit `task`."""
    n = len(arrays.episode)
    for name in ("step", "action", "reward", "terminated", "truncated"):
        if len(getattr(arrays, name)) != n:
            raise ValueError(
                f"{where}: column {name!r} has {len(getattr(arrays, name))} rows, episode has {n}"
            )
    for name in ("state", "next_state"):
        shape = np.shape(getattr(arrays, name))
        if shape != (n, task.n_dims):
            raise ValueError(
                f"{where}: column {name!r} has shape {shape}, "
                f"expected ({n}, {task.n_dims}) for task {task.id}"
            )
    actions = np.asarray(arrays.action)
    if n and (actions.min() < 0 or actions.max() >= task.n_actions):
        raise ValueError(f"{where}: column 'action' holds values outside 0..{task.n_actions - 1}")


def episodes_from_tuples(arrays: TupleArrays, task: TaskSpec | None = None) -> Iterator[EpisodeLog]:
    """The episodes of a tuple table in (episode, step) order, with global steps counted across them.

    An episode's success is judged by `task`'s rule (without a task: it terminated).
    """
    succeeded = task.succeeded if task is not None else lambda terminated, truncated: bool(terminated)
    order = np.lexsort((np.asarray(arrays.step), np.asarray(arrays.episode)))
    episode = np.asarray(arrays.episode)[order]
    bounds = np.flatnonzero(np.diff(episode)) + 1
    first = 0
    for rows in np.split(order, bounds):
        if not len(rows):
            continue
        last = rows[-1]
        yield EpisodeLog(
            episode=int(arrays.episode[last]),
            first_step=first,
            states=np.asarray(arrays.state, dtype=np.float64)[rows],
            actions=np.asarray(arrays.action, dtype=np.int64)[rows],
            rewards=np.asarray(arrays.reward, dtype=np.float64)[rows],
            final_state=np.asarray(arrays.next_state[last], dtype=np.float64),
            success=succeeded(bool(arrays.terminated[last]), bool(arrays.truncated[last])),
        )
        first += len(rows)


def tuples_to_recording(
    task: TaskSpec,
    arrays: TupleArrays,
    out: str | Path,
    config: LoggerConfig | None = None,
    progress: bool = True,
) -> tuple[int, int]:
    """Write the tuples' episodes to the recording `out`; returns (episodes, steps) written."""
    check_arrays(task, arrays, f"tuples of task {task.id}")
    episodes = list(episodes_from_tuples(arrays, task))
    with open_logger(out, task, config) as logger:
        for ep in tqdm(episodes, desc=f"replay {Path(out).name}", unit="episode", disable=not progress):
            logger.log_episode(ep)
        return logger.episodes, logger.steps


def dataset_to_recording(path: str | Path, out: str | Path, progress: bool = True) -> tuple[int, int]:
    """Open the dataset at `path` with the store and write its episodes to the recording `out`."""
    dataset = open_dataset(Path(path))
    manifest = dataset.manifest
    config = LoggerConfig(
        description=f"Dataset `{path}`: {manifest.episodes} episodes of agent `{manifest.agent}`, "
        "replayed from its tuples."
    )
    return tuples_to_recording(manifest.task, dataset.arrays(), out, config, progress)
