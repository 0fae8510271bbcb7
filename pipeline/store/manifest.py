"""`manifest.json`: what a dataset holds, who made it, and a checksum per data file.

The writer puts a manifest with `complete: false` in the folder before it
writes any tuple and replaces it (atomically) with the final one at close, so
a folder whose recording died never looks complete.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pipeline.core import files
from pipeline.store import strict
from pipeline.store.schema import MANIFEST, READABLE_VERSIONS, SCHEMA_VERSION, DatasetError
from pipeline.tasks.spec import TaskSpec


@dataclass(frozen=True)
class Session:
    """One `timbrel record` run that added episodes (a dataset grows by `--append`)."""

    seed: int
    """Seed of the trial: task initialization and agent."""
    params: dict[str, Any]
    """The agent's parameters for this run."""
    first_episode: int
    """Id of the first episode this run added."""
    created: str
    """UTC time the run started, ISO 8601."""


@dataclass(frozen=True)
class FileEntry:
    """A data file of the dataset and what it must hash to."""

    format: str
    """Storage format that wrote it (`parquet`, `mcap`)."""
    bytes: int
    """Size in bytes."""
    sha256: str
    """Hex SHA-256 of the whole file."""


@dataclass(frozen=True)
class Manifest:
    """Everything about a dataset except the tuples themselves."""

    task: TaskSpec
    """The task the tuples come from: variables with ranges, actions, physics."""
    agent: str
    """Name of the agent (in `pipeline.agents.AGENTS`) that acted."""
    sessions: tuple[Session, ...]
    """The recording runs, in order."""
    formats: tuple[str, ...]
    """Formats the dataset holds (`parquet`, `mcap`)."""
    episode_lengths: tuple[int, ...] = ()
    """Transitions of each episode, by episode id."""
    episode_goals: tuple[bool, ...] = ()
    """Whether each episode ended at the goal."""
    complete: bool = False
    """False while recording, or after a crash until `timbrel verify --repair`."""
    files: dict[str, FileEntry] = field(default_factory=dict)
    """Data files by name, with their checksums (filled at close)."""
    created: str = ""
    """UTC time the dataset was created, ISO 8601."""
    tool_version: str = ""
    """`pipeline.__version__` of the timbrel that last wrote it."""
    schema_version: int = field(default=SCHEMA_VERSION, compare=False)
    """Layout version read (a manifest is written in `SCHEMA_VERSION`'s); readers refuse versions they do
    not know."""
    notes: tuple[str, ...] = ()
    """What happened to the dataset beyond recording (e.g. a repair)."""
    declared_counts: dict[str, int] | None = field(default=None, compare=False, repr=False)
    """The `counts` the manifest file holds (None: none read); `counts` is what its lists add up to, and
    `checks.declared_counts_problem` compares the two."""

    @property
    def params(self) -> dict[str, Any]:
        """The agent's parameters (of the first recording run)."""
        return self.sessions[0].params if self.sessions else {}

    @property
    def seed(self) -> int:
        """Seed of the first recording run."""
        return self.sessions[0].seed if self.sessions else 0

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(s.seed for s in self.sessions)

    @property
    def episodes(self) -> int:
        return len(self.episode_lengths)

    @property
    def transitions(self) -> int:
        return int(sum(self.episode_lengths))

    @property
    def goals(self) -> int:
        """Episodes that reached the goal."""
        return int(sum(self.episode_goals))

    @property
    def counts(self) -> dict[str, int]:
        """Episodes, transitions and goals (as stored in the manifest and inside each data file)."""
        return {"episodes": self.episodes, "transitions": self.transitions, "goals": self.goals}

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,  # what it is once written by this code
            "complete": self.complete,
            "task": self.task.to_dict(),
            "agent": self.agent,
            "sessions": [vars(s) for s in self.sessions],
            "formats": list(self.formats),
            "counts": self.counts,
            "episode_lengths": list(self.episode_lengths),
            "episode_goals": list(self.episode_goals),
            "files": {name: vars(f) for name, f in self.files.items()},
            "created": self.created,
            "tool_version": self.tool_version,
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: Path) -> Manifest:
        """The manifest in `data`, every field of its exact JSON type (`counts` kept as `declared_counts`
        for `checks.declared_counts_problem`); else a `DatasetError` naming `where` and the field."""
        f = strict.Fields(data, str(where))
        version = f.data.get("schema_version")
        if type(version) is not int or version not in READABLE_VERSIONS:
            kind = "" if type(version) is int else f" ({strict.json_type(version)})"
            readable = " and ".join(str(v) for v in READABLE_VERSIONS)
            raise DatasetError(
                f"{where}: schema version {version!r}{kind}, this timbrel reads versions {readable} "
                "(a whole number); use the timbrel version that wrote it, or re-record the dataset"
            )
        lengths = f.items("episode_lengths", lambda v, name: _length(f, v, name))
        goals = f.items("episode_goals", lambda v, name: f.element(v, name, bool))
        if len(goals) != len(lengths):
            f.fail(f"has {len(goals)} entries for {len(lengths)} episode_lengths", "episode_goals")
        manifest = cls(
            task=strict.read_task(f.get("task", dict), str(where)),
            agent=f.get("agent", str),
            sessions=f.items("sessions", lambda v, name: _session(v, str(where), name)),
            formats=f.items("formats", lambda v, name: f.element(v, name, str)),
            episode_lengths=lengths,
            episode_goals=goals,
            complete=f.get("complete", bool),
            files={name: _file_entry(v, str(where), name) for name, v in f.get("files", dict).items()},
            created=f.get("created", str),
            tool_version=f.get("tool_version", str),
            notes=f.items("notes", lambda v, name: f.element(v, name, str), []),
            declared_counts=_declared_counts(f),
            schema_version=version,
        )
        if len(set(manifest.formats)) != len(manifest.formats):
            f.fail(f"lists {list(manifest.formats)}; name each format once", "formats")
        return manifest

    def with_counts(self, lengths: list[int], goals: list[bool]) -> Manifest:
        return replace(self, episode_lengths=tuple(lengths), episode_goals=tuple(goals), declared_counts=None)


def _length(f: strict.Fields, value: object, name: str) -> int:
    n = f.element(value, name, int)
    if n < 1:
        f.fail(f"is {n}: an episode holds at least one tuple", name)
    return n


def _session(data: object, where: str, name: str) -> Session:
    s = strict.Fields(data, where, name)
    return Session(s.whole("seed"), s.get("params", dict), s.whole("first_episode"), s.get("created", str))


def _file_entry(data: object, where: str, name: str) -> FileEntry:
    e = strict.Fields(data, where, f"files.{name}")
    digest = e.get("sha256", str)
    if len(digest) != 64 or digest.strip("0123456789abcdef"):
        e.fail(f"is {digest!r:.20}, not 64 hex digits", "sha256")
    return FileEntry(e.get("format", str), e.whole("bytes"), digest)


def _declared_counts(f: strict.Fields) -> dict[str, int] | None:
    """`counts` (optional: manifests before it lacked it), each a whole number >= 0."""
    if "counts" not in f.data:
        return None
    counts = strict.Fields(f.data["counts"], f.where, "counts")
    return {key: counts.whole(key) for key in ("episodes", "transitions", "goals")}


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file, hashed through a read-only map (no copy into Python buffers)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size:
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m, memoryview(m) as view:
                digest.update(view)
    return digest.hexdigest()


def read_manifest(folder: Path) -> Manifest:
    """The manifest of a dataset folder, or a `DatasetError` saying what is wrong."""
    path = folder / MANIFEST
    found = files.kind(folder)
    if found.startswith("missing"):
        raise DatasetError(f"{folder}: no such dataset folder; record one with timbrel record --out {folder}")
    if found != "a folder":
        raise DatasetError(
            f"{folder}: {found}, not a dataset folder; record one with timbrel record --out FOLDER"
        )
    found = files.kind(path)
    if found != "a file":
        raise DatasetError(
            f"{path}: {found}, so {folder} is not a timbrel dataset; "
            f"record one with timbrel record --out {folder}"
        )
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable ({exc}); re-record the dataset") from None
    deep = files.nesting_problem(text)
    if deep:  # the JSON parser recurses once per level: refuse before it runs out of stack
        raise DatasetError(f"{path}: not a timbrel manifest ({deep}); re-record the dataset")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc}); re-record the dataset") from None
    return Manifest.from_dict(data, path)


def write_manifest(folder: Path, manifest: Manifest) -> None:
    """Write atomically: a reader sees the old manifest or the new one, never half of one."""
    path = folder / MANIFEST
    tmp = path.with_suffix(".json.tmp")
    data = manifest.to_dict()
    # One line per per-episode list, so the manifest stays readable with thousands of episodes.
    compact = {k: json.dumps(data[k]) for k in ("episode_lengths", "episode_goals")}
    data.update({k: f"@{k}@" for k in compact})
    text = json.dumps(data, indent=2)
    for k, v in compact.items():
        text = text.replace(f'"@{k}@"', v)
    tmp.write_text(text + "\n")
    os.replace(tmp, path)
