"""Reading datasets: `open_dataset(path)` gives the manifest, the episode index and the tuples.

    ds = open_dataset("datasets/random-mc2d")
    ds.manifest.task.variable_names          # ('x', 'x_dot')
    t = ds.arrays(action=2, episodes=[0, 1])  # TupleArrays of NumPy arrays

Opening checks the manifest (present, known schema version, complete); every
read checks the file's size, and its SHA-256 before anything is returned, and
runs the cheap checks of `checks.py` on what it read (the file's own metadata
against the manifest, the values, and on a whole read the episodes and the
counts), so a damaged or mislabeled dataset gives a `DatasetError` naming the
file and the fix, never a wrong answer. The SHA-256 is computed once per file
version in a process and then trusted while the file's stamp (size, mtime,
ctime, inode) is unchanged (`checksums.py`); `timbrel verify` hashes every
file every time and also compares the formats with each other.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.core import files
from pipeline.store import checks, checksums
from pipeline.store.formats.storage import get_storage
from pipeline.store.manifest import Manifest, read_manifest
from pipeline.store.schema import MANIFEST, DatasetError, EpisodeIndex, TupleArrays


@dataclass
class Dataset:
    """An open dataset folder."""

    path: Path
    """The folder."""
    manifest: Manifest
    """Its manifest."""
    rehash: bool = False
    """Hash a file at every read (`timbrel verify`), not once per file version and process."""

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
        path = self._check_size(fmt)
        self._check_sha256(path)
        return path

    def _check_size(self, fmt: str) -> Path:
        if fmt not in self.manifest.formats:
            raise DatasetError(
                f"{self.path} holds no {fmt} file (it has {', '.join(self.manifest.formats)}); "
                f"make one with timbrel convert {self.path} --to {fmt}"
            )
        path = self.file(fmt)
        problem = files.file_problem(path)
        if problem:
            raise DatasetError(f"{path}: {problem}; rebuild it with timbrel convert {self.path} --to {fmt}")
        entry = self.manifest.files.get(path.name)
        if entry is None or path.stat().st_size != entry.bytes:
            raise DatasetError(
                f"{path}: size differs from {self.path / MANIFEST} (the file is truncated or was "
                f"replaced); run timbrel verify --repair {self.path}"
            )
        return path

    def _check_sha256(self, path: Path) -> None:
        if not checksums.matches(path, self.manifest.files[path.name].sha256, self.rehash):
            raise DatasetError(
                f"{path}: checksum mismatch with {self.path / MANIFEST} (the file changed since it was "
                f"written); run timbrel verify --repair {self.path}"
            )

    def _hash_needed(self, path: Path) -> bool:
        return self.rehash or not checksums.is_remembered(path, self.manifest.files[path.name].sha256)

    def arrays(
        self,
        action: int | None = None,
        episodes: Sequence[int] | None = None,
        format: str | None = None,
        check: bool = True,
    ) -> TupleArrays:
        """The tuples, optionally only those of one action and/or some episodes.

        With `episodes`, only the part of the file that holds them is read
        (Parquet row groups, MCAP chunks) and contiguous rows are zero-copy views.
        With `check` (the default), the tuples pass the cheap checks of `checks.py`
        before anything is returned: the file's metadata against the manifest, and
        the content checks on the rows read (on a whole read also the episodes and
        the counts); `timbrel verify` reads with `check=False` and runs them itself.
        """
        fmt = format or self.default_format()
        storage = get_storage(fmt)
        path = self._check_size(fmt)
        task = self.manifest.task
        sha, facts = self.manifest.files[path.name].sha256, self._facts(fmt)
        check = check and not (episodes is None and checksums.was_checked(path, sha, facts))
        if check:
            counts = self.manifest.counts if self.manifest.complete else None
            self._refuse(path, checks.meta_problem(storage.meta(path), self.manifest, counts))
        t = self._read_hashed(path, fmt, episodes)
        if episodes is None and len(t) != self.manifest.transitions:
            raise DatasetError(
                f"{path}: {len(t)} tuples where {self.path / MANIFEST} says {self.manifest.transitions}; "
                f"run timbrel verify --repair {self.path}"
            )
        if check:
            self._refuse(path, self._content_problem(t, episodes is None))
            declared = checks.declared_counts_problem(self.manifest) if episodes is None else ""
            if declared:  # the files agree with the lists: it is the manifest's counts that are wrong
                raise DatasetError(
                    f"{self.path / MANIFEST}: {declared}; run timbrel verify --repair {self.path}"
                )
            if episodes is None:
                checksums.remember_checked(path, sha, facts)
        if action is not None:
            if not 0 <= action < task.n_actions:
                raise DatasetError(f"no action {action}: task {task.id} has actions 0..{task.n_actions - 1}")
            t = t.take(t.action == action)
        return t

    def _read_hashed(self, path: Path, fmt: str, episodes: Sequence[int] | None) -> TupleArrays:
        storage, task = get_storage(fmt), self.manifest.task
        read = (
            (lambda: storage.read(path, task))
            if episodes is None
            else lambda: self._read_episodes(episodes, fmt)
        )
        if not self._hash_needed(path):
            return read()
        # Hash while the file is decoded (both release the GIL); nothing is returned before it matches.
        with ThreadPoolExecutor(max_workers=1) as pool:
            checked = pool.submit(self._check_sha256, path)
            try:
                return read()
            finally:
                checked.result()

    def _facts(self, fmt: str) -> tuple[object, ...]:
        """What a file's content checks depend on (a read against another manifest checks it again)."""
        m = self.manifest
        return (fmt, m.task, m.agent, m.complete, m.episode_lengths, m.episode_goals)

    def _content_problem(self, t: TupleArrays, whole: bool) -> str:
        task = self.manifest.task
        if not whole:
            return checks.values_problem(t, task)  # some episodes: their rows only
        problem, index = checks.tuples_problem(t, task)
        if problem or index is None:
            return problem
        return checks.counts_problem(index, self.manifest)

    def _refuse(self, path: Path, problem: str) -> None:
        if problem:
            raise DatasetError(
                f"{path}: {problem}; the dataset fails its checks: run timbrel verify {self.path}"
            )

    def _read_episodes(self, episodes: Sequence[int], fmt: str) -> TupleArrays:
        rows = self.episodes.rows(np.asarray(episodes, dtype=np.int64))
        lo, hi = (int(rows.min()), int(rows.max()) + 1) if rows.size else (0, 0)
        t = get_storage(fmt).read_rows(self.file(fmt), self.manifest.task, lo, hi)
        rows = rows - lo
        if rows.size == len(t) and np.array_equal(rows, np.arange(len(t))):
            return t  # contiguous episodes in order: views
        return t.take(rows)


def open_dataset(path: Path | str, check: bool = True, rehash: bool = False) -> Dataset:
    """Open a dataset folder; with `check`, refuse an incomplete one (see `timbrel verify --repair`).

    With `rehash`, every read hashes its file again instead of trusting an earlier check of it.
    """
    folder = Path(path)
    manifest = read_manifest(folder)
    if check and not manifest.complete:
        raise DatasetError(
            f"{folder}: incomplete dataset (its recording was interrupted or is still running); "
            f"run timbrel verify --repair {folder} to keep every finished episode"
        )
    return Dataset(folder, manifest, rehash=rehash)
