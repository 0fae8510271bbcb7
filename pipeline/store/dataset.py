"""Reading datasets: `open_dataset(path)` gives the manifest, the episode index and the tuples.

    ds = open_dataset("datasets/random-mc2d")
    ds.manifest.task.variable_names          # ('x', 'x_dot')
    t = ds.arrays(action=2, episodes=[0, 1])  # TupleArrays of NumPy arrays

Opening checks the manifest (present, known schema version, complete) and the
size and SHA-256 of each file before it is read, so a damaged dataset gives a
`DatasetError` naming the file and the fix, never a wrong answer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.store.manifest import Manifest, read_manifest, sha256
from pipeline.store.schema import MANIFEST, DatasetError, EpisodeIndex, TupleArrays, check_finite
from pipeline.store.storage import get_storage


@dataclass
class Dataset:
    """An open dataset folder."""

    path: Path
    """The folder."""
    manifest: Manifest
    """Its manifest."""
    verified: set[str] = field(default_factory=set)
    """Data files whose checksum has been checked since opening."""

    @property
    def episodes(self) -> EpisodeIndex:
        """Episode id, first row, length and goal of every episode."""
        m = self.manifest
        return EpisodeIndex.from_lengths(np.array(m.episode_lengths), np.array(m.episode_goals))

    def file(self, fmt: str) -> Path:
        return self.path / get_storage(fmt).filename

    def default_format(self) -> str:
        return "parquet" if "parquet" in self.manifest.formats else self.manifest.formats[0]

    def check_file(self, fmt: str) -> Path:
        """The path of a format's file after checking its size and SHA-256 against the manifest."""
        if fmt not in self.manifest.formats:
            raise DatasetError(
                f"{self.path} holds no {fmt} file (it has {', '.join(self.manifest.formats)}); "
                f"make one with timbrel convert {self.path} --to {fmt}"
            )
        path = self.file(fmt)
        if path.name in self.verified:
            return path
        entry = self.manifest.files.get(path.name)
        if not path.is_file():
            raise DatasetError(f"{path}: missing; rebuild it with timbrel convert {self.path} --to {fmt}")
        if entry is None or path.stat().st_size != entry.bytes or sha256(path) != entry.sha256:
            raise DatasetError(
                f"{path}: checksum mismatch with {self.path / MANIFEST} (the file changed or is "
                f"truncated); run timbrel verify --repair {self.path}"
            )
        self.verified.add(path.name)
        return path

    def arrays(
        self,
        action: int | None = None,
        episodes: Sequence[int] | None = None,
        format: str | None = None,
    ) -> TupleArrays:
        """The tuples, optionally only those of one action and/or some episodes.

        With `episodes`, only the part of the file that holds them is read
        (Parquet row groups, MCAP chunks) and contiguous rows are zero-copy views.
        """
        fmt = format or self.default_format()
        storage = get_storage(fmt)
        path = self.check_file(fmt)
        task = self.manifest.task
        if episodes is None:
            t = storage.read(path, task)
            offset = 0
        else:
            rows = self.episodes.rows(np.asarray(episodes, dtype=np.int64))
            lo, hi = (int(rows.min()), int(rows.max()) + 1) if rows.size else (0, 0)
            t = storage.read_rows(path, task, lo, hi)
            rows = rows - lo
            offset = lo
            if not (rows.size == len(t) and np.array_equal(rows, np.arange(len(t)))):
                t = t.take(rows)
        self._check_rows(t, path, offset if episodes is None else None)
        check_finite(t, path)
        if action is not None:
            if not 0 <= action < task.n_actions:
                raise DatasetError(f"no action {action}: task {task.id} has actions 0..{task.n_actions - 1}")
            t = t.take(t.action == action)
        return t

    def _check_rows(self, t: TupleArrays, path: Path, whole: int | None) -> None:
        if whole is not None and len(t) != self.manifest.transitions:
            raise DatasetError(
                f"{path}: {len(t)} tuples where {self.path / MANIFEST} says {self.manifest.transitions}; "
                f"run timbrel verify --repair {self.path}"
            )


def open_dataset(path: Path | str, check: bool = True) -> Dataset:
    """Open a dataset folder; with `check`, refuse an incomplete one (see `timbrel verify --repair`)."""
    folder = Path(path)
    manifest = read_manifest(folder)
    if check and not manifest.complete:
        raise DatasetError(
            f"{folder}: incomplete dataset (its recording was interrupted or is still running); "
            f"run timbrel verify --repair {folder} to keep every finished episode"
        )
    return Dataset(folder, manifest)
