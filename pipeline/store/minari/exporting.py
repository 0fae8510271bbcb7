"""Minari interop, export side: a timbrel dataset as a Minari dataset (Farama's offline-RL standard).

    timbrel export datasets/random-mc2d --to minari --name timbrel/random-mc2d-v0

One Minari episode per timbrel episode: observations are the episode's states
followed by its last next state, so `observations[t]`, `actions[t]`,
`rewards[t]`, `observations[t + 1]`, `terminations[t]` and `truncations[t]`
are tuple t. The observation space is the task's `Box` (its variables'
ranges, float64, so no value is rounded), the action space `Discrete(n)`; the
env spec is the task's Gymnasium id, and the metadata key `timbrel` holds the
manifest (task, agent, sessions) so that `timbrel import` restores it.

Minari is an optional dependency (`pip install 'timbrel[minari]'`), imported
only when a command needs it. Its datasets root is Minari's own
(`MINARI_DATASETS_PATH`, else `~/.minari/datasets`: Minari's setting, found
as Minari finds it, and made only by an export) unless a `root` folder is
given.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

import pipeline
from pipeline import tasks
from pipeline.store.dataset import Dataset, open_dataset
from pipeline.store.schema import DatasetError
from pipeline.store.verify import verify
from pipeline.store.writer import manifest_summary
from pipeline.tasks.spec import TaskSpec

PREFIX = "minari:"
"""How a Minari dataset is named where a dataset folder is expected (`--source minari:NAME`)."""
DATA_FORMATS = ("hdf5", "arrow")
"""Minari storage formats timbrel writes (`hdf5` is Minari's default)."""
METADATA_KEY = "timbrel"
"""Key of the Minari dataset metadata that holds the timbrel manifest."""
PAYLOAD_KEY = "payload_sha256"
"""Key, inside the `timbrel` metadata, of the SHA-256 of the exported episodes (`PayloadDigest`)."""
NAMESPACE_FILE = "namespace_metadata.json"
"""What marks a Minari namespace folder (Minari's `create_namespace` writes it)."""


def require_minari() -> ModuleType:
    """The `minari` module, or a `DatasetError` saying how to install it."""
    try:
        import minari
    except ImportError:
        raise DatasetError("Minari interop needs the minari package: pip install 'timbrel[minari]'") from None
    return minari


def check_name(name: str) -> str:
    """`name` if Minari accepts it as a dataset id (`[NAMESPACE/]NAME-vN`), else a `DatasetError`."""
    require_minari()
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(name)
    except (ValueError, TypeError):  # TypeError: Minari 0.5 fails so on an id without -vN
        raise DatasetError(
            f"{name!r} is not a Minari dataset name: use [NAMESPACE/]NAME-vVERSION "
            "(a namespace has 2 characters or more), e.g. timbrel/random-mc2d-v0"
        ) from None
    return name


def dataset_folder(name: str, root: Path | None) -> Path:
    """The folder of Minari dataset `name`: under `root`, or under Minari's own datasets root.

    Absolute: Minari 0.5 sizes a dataset by joining its folder with paths that already contain it, which
    fails for a relative folder.
    """
    check_name(name)
    return (Path(root) if root is not None else minari_root()).absolute() / name


def minari_root() -> Path:
    """Minari's own datasets root, found as Minari finds it (`MINARI_DATASETS_PATH`, else
    ~/.minari/datasets), without making it: Minari's `get_dataset_path` makes the folder even for a
    lookup that then fails. An export makes it when it writes."""
    setting = os.environ.get("MINARI_DATASETS_PATH")  # Minari's setting, read on its behalf
    return Path(setting) if setting is not None else Path.home() / ".minari" / "datasets"


def default_name(dataset: Path) -> str:
    """`timbrel/FOLDER-v0` for the dataset folder FOLDER (characters Minari refuses become `-`)."""
    stem = re.sub(r"[^-\w]", "-", Path(dataset).resolve().name).strip("-") or "dataset"
    return f"timbrel/{stem}-v0"


def task_spaces(task: TaskSpec) -> tuple[Any, Any]:
    """The task's observation space (its `Box`, float64) and action space (`Discrete`)."""
    from gymnasium import spaces

    return spaces.Box(task.low, task.high, dtype=np.float64), spaces.Discrete(task.n_actions)


@dataclass(frozen=True)
class ExportConfig:
    """What to export and where."""

    dataset: Path
    """The timbrel dataset folder."""
    name: str | None = None
    """Minari dataset id; None: `timbrel/FOLDER-v0`."""
    root: Path | None = None
    """Minari datasets root to write under; None: Minari's own (`MINARI_DATASETS_PATH` or ~/.minari)."""
    overwrite: bool = False
    """Replace a Minari dataset of the same name."""
    data_format: str = "hdf5"
    """Minari storage format: hdf5 (Minari's default) or arrow."""

    def __post_init__(self) -> None:
        if self.data_format not in DATA_FORMATS:
            raise ValueError(
                f"--data-format must be one of {', '.join(DATA_FORMATS)}, got {self.data_format!r}"
            )


@dataclass(frozen=True)
class Exported:
    """What `export_minari` wrote."""

    name: str
    """Minari dataset id (`minari.load_dataset(name)`)."""
    folder: Path
    """Its folder."""
    episodes: int
    steps: int


def export_minari(cfg: ExportConfig) -> Exported:
    """Write the dataset as a Minari dataset; refuses a dataset that fails `timbrel verify`."""
    minari = require_minari()
    name = check_name(cfg.name or default_name(cfg.dataset))
    problems = [c.problem for c in verify(Path(cfg.dataset)) if not c.ok]
    if problems:
        raise DatasetError(
            f"{cfg.dataset}: not exported, it fails timbrel's checks ({problems[0]}); "
            f"run timbrel verify {cfg.dataset}"
        )
    ds = open_dataset(cfg.dataset)
    folder = dataset_folder(name, cfg.root)
    _check_free(folder, name, cfg.overwrite)
    tmp = folder.parent / f".{folder.name}.tmp-{os.getpid()}"
    made = [p for p in (folder.parent, *folder.parent.parents) if not p.exists()]  # innermost first
    done = False
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        _write(tmp / "data", ds, name, cfg.data_format, minari.__version__)
        _swap_in(tmp, folder)
        _mark_namespaces(folder, name)
        done = True
    except OSError as exc:
        raise DatasetError(
            f"{exc.filename or folder}: cannot write the Minari dataset ({exc.strerror}); "
            "choose another --root or free the disk"
        ) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        for made_here in made if not done else ():
            with contextlib.suppress(OSError):  # not empty: something else lives there now
                made_here.rmdir()
    return Exported(name, folder, ds.manifest.episodes, ds.manifest.transitions)


def _check_free(folder: Path, name: str, overwrite: bool) -> None:
    """Refuse an existing Minari dataset without `overwrite`, and anything else that is in the way."""
    if (folder / "data" / "metadata.json").is_file():
        if not overwrite:
            raise DatasetError(
                f"Minari dataset {name} already exists at {folder}; pass --overwrite to replace it "
                "or choose another --name"
            )
        return
    if folder.is_file() or (folder.is_dir() and any(folder.iterdir())):
        raise DatasetError(f"{folder}: exists and is not a Minari dataset; choose another --name or --root")


def _env_spec(task: TaskSpec) -> Any:
    """The task's Gymnasium spec when the task is one of ours as registered, else None."""
    import gymnasium as gym

    return gym.spec(task.gym_id) if tasks.SPECS.get(task.id) == task else None


def _write(data: Path, ds: Dataset, name: str, data_format: str, minari_version: str) -> None:
    from minari.dataset.minari_storage import MinariStorage

    m = ds.manifest
    observations, actions = task_spaces(m.task)
    storage = MinariStorage.new(
        data,
        observation_space=observations,
        action_space=actions,
        env_spec=_env_spec(m.task),
        data_format=data_format,
    )
    digest = PayloadDigest()
    storage.update_episodes(digest.add_buffer(buffer) for buffer in _episodes(ds))
    storage.update_metadata(
        {
            "dataset_id": name,
            "minari_version": minari_version,
            "algorithm_name": m.agent,
            "description": f"{m.episodes} episodes of timbrel task {m.task.id} ({m.task.description}) "
            f"by agent {m.agent}, exported by timbrel {pipeline.__version__}",
            "requirements": [f"timbrel>={pipeline.__version__}"],
            METADATA_KEY: {**manifest_summary(m), PAYLOAD_KEY: digest.hexdigest()},
        }
    )


class PayloadDigest:
    """SHA-256 of a Minari dataset's episodes, whatever its storage format: each episode's observations
    (float64), actions (int64), rewards (float64), terminations and truncations (bool), with their shapes.

    Minari's formats keep no checksum of their own, so `timbrel export` stores this one in its metadata
    (`PAYLOAD_KEY`) and `timbrel import` recomputes it from what Minari reads back."""

    def __init__(self) -> None:
        self._sha = hashlib.sha256()

    def add(self, obs: Any, actions: Any, rewards: Any, terminations: Any, truncations: Any) -> None:
        for values, dtype in (
            (obs, np.float64),
            (actions, np.int64),
            (rewards, np.float64),
            (terminations, np.bool_),
            (truncations, np.bool_),
        ):
            array = np.ascontiguousarray(values, dtype=dtype)
            self._sha.update(repr(array.shape).encode())
            self._sha.update(array.tobytes())

    def add_buffer(self, buffer: Any) -> Any:
        """`buffer` (an `EpisodeBuffer`), after adding it."""
        self.add(buffer.observations, buffer.actions, buffer.rewards, buffer.terminations, buffer.truncations)
        return buffer

    def hexdigest(self) -> str:
        return self._sha.hexdigest()


def _episodes(ds: Dataset) -> Iterator[Any]:
    """One Minari `EpisodeBuffer` per episode, made as Minari's writer asks for it."""
    from minari.data_collector import EpisodeBuffer

    t = ds.arrays()
    index = ds.episodes
    for first, length in zip(index.first_row.tolist(), index.length.tolist(), strict=True):
        rows = slice(first, first + length)
        yield EpisodeBuffer(
            observations=np.concatenate([t.state[rows], t.next_state[first + length - 1 : first + length]]),
            actions=t.action[rows].astype(np.int64),
            rewards=t.reward[rows],
            terminations=t.terminated[rows],
            truncations=t.truncated[rows],
            infos={},  # Minari's readers expect a dict (None breaks `EpisodeData.__repr__`)
        )


def _swap_in(tmp: Path, folder: Path) -> None:
    """Put the finished `tmp` in place of `folder`; a reader sees the old dataset or the new one."""
    if not folder.exists():
        os.replace(tmp, folder)
        return
    old = folder.parent / f".{folder.name}.old-{os.getpid()}"
    os.replace(folder, old)
    os.replace(tmp, folder)
    shutil.rmtree(old, ignore_errors=True)


def _mark_namespaces(folder: Path, name: str) -> None:
    """Mark each namespace folder of `name` as Minari's `create_namespace` would (empty metadata)."""
    for level in range(name.count("/")):
        namespace = folder.parents[level]
        marker = namespace / NAMESPACE_FILE
        if not marker.exists():
            marker.write_text(json.dumps({}))
