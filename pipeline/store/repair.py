"""`timbrel verify --repair`: rebuild every format from the copy of the tuples whose content proves the most.

After a crash (journals, `.tmp` files, `complete: false`) or damage (a
truncated, altered or disagreeing file), every file a format may have left
(final file, journal, `.tmp`) is a candidate copy, holding its finished
episodes. A copy must pass the content checks of `checks.py`, and its own
metadata, where it has any, must name the manifest's task and agent (repair
never relabels a dataset). It is then trusted for what its content proves,
strongest first (`Proof`):

1. its checksum matches the manifest's (a `.tmp` file: the entry of the file
   it replaces, as `commit.swap_in` writes it);
2. its own metadata names the task and the agent;
3. the task's dynamics confirm every row (only for a task whose dynamics
   timbrel knows, `checks.knows_dynamics`; a copy without metadata of any
   other task is refused).

Whether the manifest lists a file proves nothing. Among copies of the same
proof, the one holding the most finished episodes wins, then a final file over
a `.tmp` over a journal, then Parquet; so repair never writes fewer finished
episodes than the best trusted copy holds. When another copy of the same proof
differs from it in rows both hold, the task's dynamics decide: the one copy
whose differing rows follow the physics is kept; when both or neither do,
repair refuses and names the rows. The repair, what it kept and what it
dropped, is noted in the manifest.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from enum import IntEnum
from pathlib import Path

import numpy as np

from pipeline.store import checks, checksums
from pipeline.store.commit import LEFTOVER_SUFFIXES, remove_files
from pipeline.store.formats.storage import get_storage
from pipeline.store.lock import FolderLock
from pipeline.store.manifest import FileEntry, Manifest, now, read_manifest
from pipeline.store.schema import MANIFEST, DatasetError, TupleArrays
from pipeline.store.verify import verify
from pipeline.store.writer import write_files


class Proof(IntEnum):
    """What a copy's content proves, weakest first."""

    DYNAMICS = 1
    """It has no timbrel metadata; the task's physics gives every next state from its state and action."""
    METADATA = 2
    """Every check passes and its own metadata names the manifest's task and agent."""
    CHECKSUM = 3
    """Its size and SHA-256 are the manifest's."""


def _proof_text(proof: Proof, m: Manifest) -> str:
    return {
        Proof.CHECKSUM: "its checksum matches the manifest",
        Proof.METADATA: f"its metadata names task {m.task.id} and agent {m.agent}",
        Proof.DYNAMICS: f"no metadata of its own, proved by task {m.task.id}'s dynamics",
    }[proof]


NO_METADATA = "it has no timbrel metadata"
KINDS = ("journal", "tmp", "final")
"""The files a format may leave, least finished first."""


@dataclass(frozen=True)
class _Candidate:
    """A copy of the tuples that survived in one file."""

    fmt: str
    """Its format."""
    path: Path
    """Its file."""
    kind: str
    """One of `KINDS`."""
    tuples: TupleArrays
    """Its finished episodes."""
    proof: Proof | None
    """What its content proves; None: refused."""
    problem: str = ""
    """Why it is refused."""

    @property
    def source(self) -> str:
        return f"{self.fmt} {self.path.name}"

    @property
    def episodes(self) -> int:
        return int(self.tuples.episode[-1]) + 1

    def rank(self) -> tuple[int, int, int, bool]:
        return (self.proof or 0, self.episodes, KINDS.index(self.kind), self.fmt == "parquet")


def _matches(path: Path, entry: FileEntry | None) -> bool:
    return (
        entry is not None
        and path.stat().st_size == entry.bytes
        and checksums.matches(path, entry.sha256, rehash=True)
    )


def _candidate(folder: Path, m: Manifest, fmt: str, kind: str) -> _Candidate | None:
    storage = get_storage(fmt)
    name = {"final": storage.filename, "tmp": storage.filename + ".tmp", "journal": storage.journal}[kind]
    path = folder / name
    if not path.is_file():
        return None
    t = storage.recover(path, m.task)
    if not len(t):
        return None
    c = _Candidate(fmt, path, kind, t, None)
    try:
        meta = storage.meta(path)
    except DatasetError as exc:  # its metadata does not parse
        return replace(c, problem=str(exc))
    problem = checks.copy_problem(t, meta, m, against_manifest=False)
    if problem:
        return replace(c, problem=problem)
    if kind != "journal" and _matches(path, m.files.get(storage.filename)):
        return replace(c, proof=Proof.CHECKSUM)
    if meta.task is not None and meta.agent is not None:
        return replace(c, proof=Proof.METADATA)
    if not checks.knows_dynamics(m.task):
        return replace(
            c, problem=f"{NO_METADATA}, and the dynamics of task {m.task.id} are unknown to timbrel"
        )
    physics = checks.dynamics_problem(t, m.task, np.arange(len(t)))
    if physics:
        return replace(c, problem=f"{NO_METADATA}, and its {physics}")
    return replace(c, proof=Proof.DYNAMICS)


def _candidates(folder: Path, m: Manifest) -> list[_Candidate]:
    """Every non-empty copy of the tuples a format may have left (final file, `.tmp`, journal)."""
    found = [_candidate(folder, m, fmt, kind) for fmt in m.formats for kind in KINDS]
    return [c for c in found if c is not None]


def _refusal(folder: Path, m: Manifest, found: list[_Candidate]) -> str:
    """Why no copy can be kept, in one line."""
    if not found:
        return (
            f"{folder}: no finished episode survives in any file; make it again with timbrel record "
            f"--overwrite --out {folder} (or timbrel import ... --overwrite --out {folder}, for an import)"
        )
    why = "; ".join(f"{c.source}: {c.problem}" for c in sorted(found, key=_Candidate.rank, reverse=True))
    if all("(its metadata)" in c.problem for c in found):
        return (
            f"{folder}: cannot repair: the manifest names task {m.task.id} and agent {m.agent}, but {why}; "
            "repair never relabels a dataset: put back the manifest that came with the files, or re-record it"
        )
    if all(c.problem.startswith(NO_METADATA) for c in found):
        return (
            f"{folder}: cannot repair: nothing proves that a copy holds task {m.task.id} ({why}); "
            "repair never relabels a dataset: restore the files from a backup, or re-record it"
        )
    return f"{folder}: cannot repair: no copy passes the checks ({why}); re-record the dataset"


def _choose(folder: Path, m: Manifest, found: list[_Candidate]) -> _Candidate:
    """The copy to keep, or a `DatasetError` when none passes or two of the same proof disagree and the
    task's dynamics do not tell them apart."""
    passing = [c for c in found if c.proof is not None]
    if not passing:
        raise DatasetError(_refusal(folder, m, found))
    best = max(passing, key=_Candidate.rank)
    peers = [c for c in passing if c.proof == best.proof and c is not best]
    rivals = [c for c in peers if checks.differing_rows(best.tuples, c.tuples).size]
    if not rivals:
        return best
    rows = np.unique(np.concatenate([checks.differing_rows(best.tuples, c.tuples) for c in rivals]))
    lawful = [
        c
        for c in (best, *rivals)
        if not checks.dynamics_problem(c.tuples, m.task, rows[rows < len(c.tuples)])
    ]
    if len(lawful) == 1:
        return lawful[0]  # the only copy whose differing rows follow the physics
    differ = checks.difference_problem(best.tuples, rivals[0].tuples)
    follow = "both follow" if lawful else "neither follows"
    raise DatasetError(
        f"{folder}: cannot repair: {best.source} and {rivals[0].source} both pass every check but {differ}, "
        f"and {follow} the task's dynamics there, so neither can be chosen; restore one file from a backup "
        "or re-record the dataset"
    )


def _why_dropped(c: _Candidate, kept: _Candidate, m: Manifest) -> str:
    if c.proof is None:
        return c.problem
    if c.proof < (kept.proof or 0):
        return f"less proof: {_proof_text(c.proof, m)}"
    if c.episodes < kept.episodes:
        return "fewer finished episodes"
    return "other tuples, which the task's dynamics refute"


def _report(kept: _Candidate, found: list[_Candidate], m: Manifest) -> str:
    """What was kept, its proof, and every copy that held something else, with why it was dropped."""
    assert kept.proof is not None
    what = f"kept {kept.episodes} episodes from {kept.source} ({_proof_text(kept.proof, m)})"
    dropped = [
        f"{c.source} ({c.episodes} episodes: {_why_dropped(c, kept, m)})"
        for c in found
        if c is not kept and not c.tuples.equals(kept.tuples)
    ]
    return what + (f"; dropped {', '.join(dropped)}" if dropped else "")


def _leftovers(folder: Path, m: Manifest) -> list[Path]:
    """Journals and `.tmp`/`.old` files, which a whole dataset no longer needs."""
    names = [MANIFEST + ".tmp"]
    for fmt in m.formats:
        storage = get_storage(fmt)
        names += [storage.journal, *(storage.filename + s for s in LEFTOVER_SUFFIXES)]
    return [folder / n for n in names if (folder / n).is_file()]


def repair(path: Path) -> tuple[Manifest, str]:
    """Rebuild the dataset from its best trusted copy; returns the new manifest and what was done."""
    folder = Path(path)
    read_manifest(folder)  # refuse a folder that holds no dataset before the lock could make one
    with FolderLock(folder, "repair it"):
        return _repair(folder, read_manifest(folder))


def _repair(folder: Path, m: Manifest) -> tuple[Manifest, str]:
    if m.complete and all(c.ok for c in verify(folder)):
        left = _leftovers(folder, m)  # from a command killed before it changed the dataset
        remove_files(left)
        removed = f"; removed {', '.join(p.name for p in left)}" if left else ""
        return m, f"{folder}: nothing to repair ({m.episodes} episodes, {m.transitions} tuples){removed}"
    found = _candidates(folder, m)
    chosen = _choose(folder, m, found)
    if chosen.kind == "tmp":  # the rewrite writes the `.tmp` files anew: keep this copy out of the way
        os.replace(chosen.path, folder / get_storage(chosen.fmt).filename)
    what = _report(chosen, found, m)
    episodes = chosen.episodes
    sessions = tuple(s for s in m.sessions if s.first_episode < episodes) or m.sessions[:1]
    note = f"{now()} repaired by timbrel verify --repair: {what}"
    m = replace(m, sessions=sessions, notes=(*m.notes, note))
    m = write_files(folder, m, chosen.tuples, m.formats)
    remove_files(_leftovers(folder, m))
    return m, f"{folder}: {what} ({len(chosen.tuples)} tuples); every format rewritten"
