"""The storage interface: one implementation per format, found through `STORAGES`.

The dataset writer and reader depend only on this interface (Minari's
`_storages` layout). A format writes one file per dataset; while recording it
streams to a journal that survives `kill -9` with every finished episode, and
`close()` turns the journal (or what was written alongside it) into the final
file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pipeline.core import files
from pipeline.store.manifest import FileEntry
from pipeline.store.schema import DatasetError, EpisodeIndex, TupleArrays
from pipeline.tasks.spec import TaskSpec


@dataclass(frozen=True)
class FileInfo:
    """What a format stores about the dataset inside its own file, so the file alone describes itself."""

    task: TaskSpec
    """The task of the tuples (variable and action names come from it)."""
    agent: str
    """Agent name."""
    extra: dict[str, Any]
    """More JSON-serializable facts (e.g. the manifest without checksums), stored as file metadata."""

    def start(self) -> FileInfo:
        """What a writer knows when it starts: the task and the agent, not the final counts."""
        return FileInfo(self.task, self.agent, {})


@dataclass(frozen=True)
class FileMeta:
    """What a file says about itself, read back from its metadata; None where it says nothing (a journal
    has no counts, an Arrow IPC journal of an older timbrel no task)."""

    task: TaskSpec | None
    """The task of its tuples."""
    agent: str | None
    """The agent that recorded them."""
    counts: dict[str, int] | None
    """`episodes`, `transitions`, `goals`, as the manifest stored inside the file at close says."""

    @staticmethod
    def parse(task: str | None, agent: str | None, manifest: str | None, path: Path) -> FileMeta:
        """From the JSON texts a format stores (any of them may be absent)."""
        try:
            summary = files.loads_json(manifest, "manifest") if manifest else {}
            return FileMeta(
                TaskSpec.from_dict(files.loads_json(task, "task")) if task else None,
                agent if agent is not None else summary.get("agent"),
                {k: int(v) for k, v in summary["counts"].items()} if "counts" in summary else None,
            )
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise DatasetError(
                f"{path}: its timbrel metadata does not parse ({exc!s:.80}); run timbrel verify {path.parent}"
            ) from None


class FormatWriter(Protocol):
    """Streams episodes into one format's journal."""

    def write_episodes(self, tuples: TupleArrays, index: EpisodeIndex) -> None:
        """Append whole, checked episodes (`index` says where each lies) and flush them to the OS."""
        ...

    @property
    def staged(self) -> Path:
        """Where the file is written before it takes its final name (`NAME.tmp`, or the MCAP journal)."""
        ...

    def finish(self, info: FileInfo) -> FileEntry:
        """Finish the file, whole, where it was written (`staged`); returns its size and SHA-256."""
        ...

    def close(self, info: FileInfo) -> FileEntry:
        """`finish`, then rename the file to its final name; returns its size and SHA-256."""
        ...

    def abort(self) -> None:
        """Stop writing and leave the journal as it is (for `timbrel verify --repair`); a writer without a
        journal removes its unfinished file."""
        ...


class Storage(Protocol):
    """One file format for the tuples."""

    name: str
    """Registry key, e.g. `parquet`."""
    filename: str
    """Name of the final file in the dataset folder."""
    journal: str
    """Name of the journal the writer streams into while recording."""

    def writer(self, folder: Path, info: FileInfo, journal: bool = True) -> FormatWriter:
        """A writer streaming into `folder / journal` (replacing any old journal).

        `info` is what is known when writing starts (`extra` may be empty); `close` gets the final
        one. Without `journal` nothing survives a crash but the files already there: for rewriting
        a dataset from a copy that stays on disk until the new file replaces the old (convert,
        repair), which must not overwrite the journal it may be reading from.
        """
        ...

    def read(self, path: Path, task: TaskSpec) -> TupleArrays:
        """All tuples of a final file, checked against the schema; `DatasetError` if unreadable."""
        ...

    def read_rows(self, path: Path, task: TaskSpec, start: int, stop: int) -> TupleArrays:
        """Rows `start:stop` of a final file, reading as little of it as the format allows."""
        ...

    def recover(self, path: Path, task: TaskSpec) -> TupleArrays:
        """Every complete episode in a journal or a damaged final file (maybe none)."""
        ...

    def meta(self, path: Path) -> FileMeta:
        """What the file (final, `.tmp` or journal) says about itself, reading no tuples."""
        ...


STORAGES: dict[str, Storage] = {}
"""Storage formats by name."""


def register_storage(name: str) -> Callable[[type], type]:
    """Class decorator: instantiate the storage and add it to `STORAGES`."""

    def add(cls: type) -> type:
        STORAGES[name] = cls()
        return cls

    return add


def get_storage(name: str) -> Storage:
    try:
        return STORAGES[name]
    except KeyError:
        raise ValueError(f"unknown format {name!r}; choose one of {', '.join(STORAGES)}") from None
