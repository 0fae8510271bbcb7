"""Writing datasets: `DatasetWriter` (a context manager) and `Recorder` (a runner hook).

    with DatasetWriter(out, RunInfo(task, "random", agent.params(), seed)) as w:
        for _ in run_trial(env, agent, 100, seed, [Recorder(w)], w.first_episode):
            pass

Each finished episode is checked (its structure, and its content against the
task: `checks.py`) and flushed to every format's journal; the
manifest says `complete: false` until `close()` has written the final files,
their checksums and the counts. When appending, the old manifest stays until
every old episode is in the journals; a writer that cannot open removes what
it made (files, the folders it created) and leaves an old dataset as it was.
`rewrite` replaces a whole dataset's files from tuples in memory (`commit.py`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

import pipeline
from pipeline.store import checks
from pipeline.store.commit import LEFTOVER_SUFFIXES, put_back, read_previous, remove_files, swap_in, unchanged
from pipeline.store.dataset import open_dataset
from pipeline.store.formats.storage import STORAGES, FileInfo, FormatWriter, Storage, get_storage
from pipeline.store.lock import FolderLock
from pipeline.store.manifest import FileEntry, Manifest, Session, now, write_manifest
from pipeline.store.schema import (
    MANIFEST,
    DatasetError,
    EpisodeIndex,
    TupleArrays,
    as_episodes,
    check_structure,
)
from pipeline.store.unlink import unlink_later
from pipeline.tasks.spec import TaskSpec

if TYPE_CHECKING:
    from pipeline.core.agent import Agent, Transition
    from pipeline.core.loop import EpisodeResult

Mode = Literal["new", "append", "overwrite"]
FORMATS: tuple[str, ...] = ("parquet", "mcap")


@dataclass(frozen=True)
class RunInfo:
    """Who produced the tuples about to be written."""

    task: TaskSpec
    """The task being run."""
    agent: str
    """Agent name (a key of `pipeline.agents.AGENTS`)."""
    params: dict[str, Any]
    """The agent's parameters, JSON-serializable."""
    seed: int
    """Seed of the trial."""


def dataset_files(folder: Path) -> list[Path]:
    """The files of ours present in `folder` (manifest, data files, journals, `.tmp` and `.old` files)."""
    names = [MANIFEST, MANIFEST + ".tmp"]
    for s in STORAGES.values():
        names += [s.filename, s.journal, *(s.filename + suffix for suffix in LEFTOVER_SUFFIXES)]
    return [folder / n for n in names if (folder / n).exists()]


def check_out_folder(folder: Path) -> list[Path]:
    """The dataset files in `folder`; refuses a file in the way, or a folder holding other things and no
    dataset (`--out ~` would scatter our files among the user's, and `--overwrite` never deletes theirs)."""
    if folder.exists() and not folder.is_dir():
        raise DatasetError(f"{folder}: exists and is not a folder; choose another --out")
    existing = dataset_files(folder) if folder.is_dir() else []
    if not existing and folder.is_dir():
        other = next(iter(sorted(folder.iterdir())), None)
        if other is not None:
            raise DatasetError(
                f"{folder}: a folder that holds no dataset but other files ({other.name}, ...); "
                "write the dataset to a new or empty folder (--out)"
            )
    return existing


class DatasetWriter:
    """Streams episodes into a dataset folder; `close()` finalizes it (idempotent)."""

    def __init__(
        self, path: Path | str, run: RunInfo, *, formats: tuple[str, ...] = FORMATS, mode: Mode = "new"
    ) -> None:
        self.path = Path(path)
        self.storages = [get_storage(f) for f in formats]
        self.writers: list[FormatWriter] = []
        self._opened: list[Storage] = []
        """The formats whose files this writer made (or began to)."""
        self._made_manifest = False
        """This writer made the folder's manifest (a new dataset, or one being overwritten)."""
        self._old_manifest: bytes | None = None
        """The text of the manifest of the dataset appended to, to put back if the writer cannot open."""
        self._lock = FolderLock(self.path, "record into it").acquire()  # before any file is touched
        try:
            self._open(run, formats, mode)
        except BaseException:
            self._undo_open()
            self._lock.release()
            raise

    def _open(self, run: RunInfo, formats: tuple[str, ...], mode: Mode) -> None:
        previous = self._prepare(run, tuple(formats), mode)
        session = Session(run.seed, dict(run.params), len(self.lengths), now())
        sessions = (previous.sessions if previous else ()) + (session,)
        self.manifest = Manifest(
            task=run.task,
            agent=run.agent,
            sessions=sessions,
            formats=tuple(formats),
            created=previous.created if previous else session.created,
            tool_version=pipeline.__version__,
            notes=previous.notes if previous else (),
        ).with_counts(self.lengths, self.goals)
        if previous is None:
            self._made_manifest = True
            write_manifest(self.path, self.manifest)  # a new dataset: complete: false from here on
        start = FileInfo(run.task, run.agent, {})
        for s in self.storages:
            self._opened.append(s)  # before: a writer that fails may have made its files
            self.writers.append(s.writer(self.path, start))
        self._closed = False
        self._buffer: list[Transition] = []
        if previous is not None:
            self._copy_previous()
            # The journals hold every old episode: from here on a crash is repaired from them.
            self._old_manifest = read_previous(self.path)
            write_manifest(self.path, self.manifest)

    def _undo_open(self) -> None:
        """After a failure to open: what this writer made goes, and an old dataset stays as it was."""
        for w in self.writers:
            w.abort()
        remove_files([self.path / n for s in self._opened for n in (s.journal, s.filename + ".tmp")])
        if self._made_manifest:
            (self.path / MANIFEST).unlink(missing_ok=True)
        elif self._old_manifest is not None:
            put_back(self.path, self._old_manifest)
        self._lock.remove_created()

    @property
    def first_episode(self) -> int:
        """Id the next episode gets (the number of episodes already in the dataset)."""
        return len(self.lengths)

    def _prepare(self, run: RunInfo, formats: tuple[str, ...], mode: Mode) -> Manifest | None:
        self.lengths: list[int] = []
        self.goals: list[bool] = []
        self._previous: TupleArrays | None = None
        existing = check_out_folder(self.path)
        if mode == "append" and existing:
            return self._check_append(run, formats)
        if existing and mode == "new":
            raise DatasetError(
                f"{self.path} already holds a dataset; pass --append to add episodes or --overwrite "
                "to replace it (or choose another --out)"
            )
        for f in existing:
            unlink_later(f)
        return None  # the folder exists: the lock made it

    def _check_append(self, run: RunInfo, formats: tuple[str, ...]) -> Manifest:
        dataset = open_dataset(self.path)
        old = dataset.manifest
        where = f"cannot append to dataset {self.path}:"
        if old.task != run.task:
            raise DatasetError(
                f"{where} it holds task {old.task.id}, this run is task {run.task.id}; "
                "record into another folder (--out) instead"
            )
        if old.agent != run.agent:
            raise DatasetError(f"{where} it was recorded by agent {old.agent}, not {run.agent}; use --out")
        if set(old.formats) != set(formats):
            raise DatasetError(f"{where} it holds {'+'.join(old.formats)}; pass --format to match")
        if run.seed in old.seeds:
            raise DatasetError(f"{where} seed {run.seed} is already in it; choose another --seed")
        self._previous = dataset.arrays()
        self._previous_index = dataset.episodes
        self.lengths, self.goals = list(old.episode_lengths), list(old.episode_goals)
        return old

    def _copy_previous(self) -> None:
        t, index = self._previous, self._previous_index
        assert t is not None
        for w in self.writers:
            w.write_episodes(t, index)
        self._previous = None

    def write_episodes(self, tuples: TupleArrays) -> None:
        """Check whole episodes, number them from `first_episode`, and flush them to every format.

        The `episode` column only marks where one episode ends and the next
        begins; one call is the unit a crash keeps or loses.
        """
        if self._closed:
            raise DatasetError(f"{self.path}: the writer is closed; open a new one with mode='append'")
        episodes, index = as_episodes(tuples, self.first_episode, self.path)
        task = self.manifest.task
        problem = checks.values_problem(episodes, task) or checks.ending_problem(episodes, task)
        if problem:
            raise DatasetError(f"{self.path}: not written, the tuples do not fit task {task.id}: {problem}")
        for w in self.writers:
            w.write_episodes(episodes, index)
        self.lengths += [int(n) for n in index.length]
        self.goals += [bool(g) for g in index.goal]

    def write_episode(self, tuples: TupleArrays) -> None:
        """Check one finished episode and flush it to every format."""
        self.write_episodes(replace(tuples, episode=np.zeros(len(tuples), np.int32)))

    def add_transition(self, step: int, transition: Transition) -> None:
        """Buffer one transition of the episode in progress."""
        if step != len(self._buffer):
            raise ValueError(f"step {step} arrived where step {len(self._buffer)} was expected")
        self._buffer.append(transition)

    def end_episode(self) -> None:
        """Write the buffered episode."""
        b, self._buffer = self._buffer, []
        n = len(b)
        self.write_episode(
            TupleArrays(
                episode=np.zeros(n, np.int32),
                step=np.arange(n, dtype=np.int32),
                state=np.array([x.state for x in b], dtype=np.float64),
                action=np.array([x.action for x in b], dtype=np.int8),
                reward=np.array([x.reward for x in b], dtype=np.float64),
                next_state=np.array([x.next_state for x in b], dtype=np.float64),
                terminated=np.array([x.terminated for x in b], dtype=bool),
                truncated=np.array([x.truncated for x in b], dtype=bool),
            )
        )

    def close(self, complete: bool = True) -> Manifest:
        """Write the final files and the complete manifest; with `complete=False`, keep the journals."""
        if self._closed:
            return self.manifest
        self._closed = True
        try:
            if not complete:
                for w in self.writers:
                    w.abort()
                return self.manifest
            manifest = self.manifest.with_counts(self.lengths, self.goals)
            info = FileInfo(manifest.task, manifest.agent, {"manifest": manifest_summary(manifest)})
            files = {}
            try:
                for storage, w in zip(self.storages, self.writers, strict=True):
                    files[storage.filename] = w.close(info)
            except BaseException:
                for w in self.writers:  # the journals stay for `verify --repair`; no writer runs on
                    w.abort()
                raise
            self.manifest = replace(manifest, files=files, complete=True)
            write_manifest(self.path, self.manifest)
            return self.manifest
        finally:
            self._lock.release()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close(complete=kind is None)


def manifest_summary(manifest: Manifest) -> dict[str, Any]:
    """The manifest without per-episode lists and checksums (stored inside the data files)."""
    data = manifest.to_dict()
    for key in ("files", "episode_lengths", "episode_goals"):
        data.pop(key)
    data["complete"] = True
    return data


class Recorder:
    """A `RunHook` that records every transition of a run into a `DatasetWriter`."""

    def __init__(self, writer: DatasetWriter) -> None:
        self.writer = writer

    def on_transition(self, episode: int, step: int, transition: Transition) -> None:
        if episode != self.writer.first_episode:
            raise ValueError(
                f"episode {episode} arrived where the dataset expects episode {self.writer.first_episode}; "
                "pass first_episode=writer.first_episode to run_trial"
            )
        self.writer.add_transition(step, transition)

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        self.writer.end_episode()


def rewrite(
    folder: Path, manifest: Manifest, tuples: TupleArrays, formats: tuple[str, ...], replace_all: bool = False
) -> Manifest:
    """Write `tuples` (whole, checked episodes) as the files of `formats`; returns the complete manifest.

    The new files are written whole beside the old ones, then swapped in (`commit.py`): a failure leaves
    the folder as it was, a crash leaves the old files or the new ones for `verify --repair`. With
    `replace_all`, the dataset's other files (other formats, journals) go too. A new folder gets an
    incomplete manifest first, so a crash leaves a folder `verify --repair` knows; a failure removes it.
    """
    with FolderLock(folder, "rewrite its files") as lock:
        try:
            return write_files(folder, manifest, tuples, formats, replace_all)
        except BaseException:
            lock.remove_created()
            raise


def write_files(
    folder: Path, manifest: Manifest, tuples: TupleArrays, formats: tuple[str, ...], replace_all: bool = False
) -> Manifest:
    """`rewrite`, for a caller that holds the folder's lock."""
    index = check_structure(tuples, folder)
    manifest = manifest.with_counts([int(n) for n in index.length], [bool(g) for g in index.goal])
    previous = read_previous(folder)
    if previous is None:
        write_manifest(folder, replace(manifest, complete=False, files={}))
    try:
        files = _stage(folder, manifest, tuples, index, formats)
    except BaseException:
        if previous is None:
            (folder / MANIFEST).unlink(missing_ok=True)
        raise
    kept = {} if replace_all else manifest.files
    held = set(formats) if replace_all else set(formats) | set(manifest.formats)
    manifest = replace(
        manifest,
        files={**kept, **files},
        formats=tuple(f for f in FORMATS if f in held),
        complete=True,
        tool_version=pipeline.__version__,
    )
    ours = {MANIFEST, *files, *(name + ".tmp" for name in files)}
    others = [p for p in dataset_files(folder) if p.name not in ours] if replace_all else []
    swap_in(folder, manifest, list(files), previous)
    remove_files(others)  # the old dataset's other formats and journals
    return manifest


def _stage(
    folder: Path, manifest: Manifest, tuples: TupleArrays, index: EpisodeIndex, formats: tuple[str, ...]
) -> dict[str, FileEntry]:
    """Every format's new file, whole, as `NAME.tmp`; on a failure none stays."""
    info = FileInfo(manifest.task, manifest.agent, {"manifest": manifest_summary(manifest)})
    writers: list[FormatWriter] = []
    files: dict[str, FileEntry] = {}
    try:
        for fmt in formats:
            storage = get_storage(fmt)
            try:
                w = storage.writer(folder, info.start(), journal=False)
            except OSError as exc:
                raise unchanged(folder / (storage.filename + ".tmp"), exc, "write it") from None
            writers.append(w)
            w.write_episodes(tuples, index)
            files[storage.filename] = w.finish(info)
    except BaseException:
        for w in writers:
            w.abort()  # stopped now: a writer left running writes on into the next attempt's file
        remove_files([folder / (name + ".tmp") for name in files])
        raise
    return files
