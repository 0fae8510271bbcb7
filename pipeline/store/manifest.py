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

from pipeline.store.schema import MANIFEST, SCHEMA_VERSION, DatasetError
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
    schema_version: int = SCHEMA_VERSION
    """Layout version; readers refuse versions they do not know."""
    notes: tuple[str, ...] = ()
    """What happened to the dataset beyond recording (e.g. a repair)."""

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
            "schema_version": self.schema_version,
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
        version = data.get("schema_version") if isinstance(data, dict) else None
        if version != SCHEMA_VERSION:
            raise DatasetError(
                f"{where}: schema version {version!r}, this timbrel reads version {SCHEMA_VERSION}; "
                "use the timbrel version that wrote it, or re-record the dataset"
            )
        try:
            return cls(
                task=TaskSpec.from_dict(data["task"]),
                agent=str(data["agent"]),
                sessions=tuple(Session(**s) for s in data["sessions"]),
                formats=tuple(data["formats"]),
                episode_lengths=tuple(int(n) for n in data["episode_lengths"]),
                episode_goals=tuple(bool(g) for g in data["episode_goals"]),
                complete=bool(data["complete"]),
                files={name: FileEntry(**f) for name, f in data["files"].items()},
                created=str(data["created"]),
                tool_version=str(data["tool_version"]),
                notes=tuple(data.get("notes", ())),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{where}: invalid manifest ({exc!r}); re-record the dataset") from None

    def with_counts(self, lengths: list[int], goals: list[bool]) -> Manifest:
        return replace(self, episode_lengths=tuple(lengths), episode_goals=tuple(goals))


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
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no such dataset folder; record one with timbrel record --out {folder}")
    if not path.is_file():
        raise DatasetError(
            f"{path}: missing, so {folder} is not a timbrel dataset; "
            f"record one with timbrel record --out {folder}"
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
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
