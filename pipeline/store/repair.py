"""`timbrel verify --repair`: rebuild every format from the one copy of the tuples that can be trusted.

After a crash (journals, `complete: false`) or damage (a truncated, altered or
disagreeing file), every file a format may have left (final file, journal,
finished `.tmp`) is a candidate copy. A copy is kept only if it passes the
content checks of `checks.py` and its own metadata names the manifest's task
and agent: repair never relabels a dataset, so a manifest that disagrees with
every file is refused, not rewritten into the files. Among the passing copies
the one chosen is, in order: unaltered (its file still matches the manifest's
checksum, or it is a journal), consistent with the manifest's counts (when the
manifest is complete), the longest, the most trusted (a final file over a
journal), Parquet. When another passing copy of the same standing differs from
it in rows both hold, the task's dynamics decide: the one copy whose differing
rows follow the physics (`next_state` recomputed from `state` and `action`) is
kept; when both or neither do, nothing says which is right, and repair refuses
and names the rows. The repair is noted in the manifest.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pipeline.store import checks
from pipeline.store.dataset import Dataset
from pipeline.store.formats.storage import get_storage
from pipeline.store.manifest import Manifest, now, read_manifest
from pipeline.store.schema import DatasetError, TupleArrays, structure_problem
from pipeline.store.verify import verify
from pipeline.store.writer import rewrite


@dataclass(frozen=True)
class _Candidate:
    """A copy of the tuples that survived in one file."""

    source: str
    """Format and file name."""
    tuples: TupleArrays
    """Its whole episodes."""
    trust: int
    """2: a final file matching its checksum; 1: a journal or `.tmp` file; 0: a final file that no longer
    matches."""
    problem: str
    """What is wrong with its content or its metadata; empty if it passes every check."""
    counts_match: bool
    """Its episodes, lengths and goals equal those of a complete manifest."""

    def standing(self) -> tuple[bool, bool]:
        return (self.trust > 0, self.counts_match)

    def rank(self) -> tuple[bool, bool, int, int, bool]:
        """Unaltered copies first, then those the manifest's counts agree with, then the most tuples,
        then the most trusted, then Parquet."""
        return (*self.standing(), len(self.tuples), self.trust, self.source.startswith("parquet"))


def _candidate(folder: Path, m: Manifest, fmt: str, name: str, trust: int) -> _Candidate:
    storage = get_storage(fmt)
    path = folder / name
    t = storage.recover(path, m.task)
    try:
        problem = checks.copy_problem(t, storage.meta(path), m, against_manifest=False)
    except DatasetError as exc:  # its metadata does not parse
        problem = str(exc)
    _, index = structure_problem(t)
    counts_match = m.complete and index is not None and not checks.counts_problem(index, m)
    return _Candidate(f"{fmt} {name}", t, trust, problem, counts_match)


def _candidates(folder: Path, m: Manifest) -> list[_Candidate]:
    """Every non-empty copy of the tuples a format may have left (final file, journal, `.tmp`)."""
    found = []
    ds = Dataset(folder, m, rehash=True)
    for fmt in m.formats:
        storage = get_storage(fmt)
        # A `.tmp` file is the copy being finalized; `unlink.replace_file` may have removed the
        # final file it replaces just before a crash.
        for name, trust in ((storage.filename, 2), (storage.journal, 1), (storage.filename + ".tmp", 1)):
            if not (folder / name).is_file():
                continue
            if trust == 2:
                try:
                    ds.check_file(fmt)
                except DatasetError:
                    trust = 0  # changed since it was written: use it only if nothing else survives
            c = _candidate(folder, m, fmt, name, trust)
            if len(c.tuples):
                found.append(c)
    return found


def _refusal(folder: Path, m: Manifest, found: list[_Candidate]) -> str:
    """Why no copy can be kept, in one line."""
    if not found:
        return (
            f"{folder}: no finished episode survives in any file; record it again with timbrel record "
            f"--overwrite --out {folder}"
        )
    why = "; ".join(f"{c.source}: {c.problem}" for c in sorted(found, key=_Candidate.rank, reverse=True))
    if all("(its metadata)" in c.problem for c in found):
        return (
            f"{folder}: cannot repair: the manifest names task {m.task.id} and agent {m.agent}, but {why}; "
            "repair never relabels a dataset: put back the manifest that came with the files, or re-record it"
        )
    return f"{folder}: cannot repair: no copy passes the checks ({why}); re-record the dataset"


def _choose(folder: Path, m: Manifest, found: list[_Candidate]) -> _Candidate:
    """The copy to keep, or a `DatasetError` when none passes or two of the same standing disagree and the
    task's dynamics do not tell them apart."""
    passing = [c for c in found if not c.problem]
    if not passing:
        raise DatasetError(_refusal(folder, m, found))
    best = max(passing, key=_Candidate.rank)
    peers = [c for c in passing if c.standing() == best.standing() and c.trust == best.trust]
    rivals = [c for c in peers if c is not best and checks.differing_rows(best.tuples, c.tuples).size]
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


def repair(path: Path) -> tuple[Manifest, str]:
    """Rebuild the dataset from its best surviving copy; returns the new manifest and what was done."""
    folder = Path(path)
    m = read_manifest(folder)
    if m.complete and all(c.ok for c in verify(folder)):
        return m, f"{folder}: nothing to repair ({m.episodes} episodes, {m.transitions} tuples)"
    chosen = _choose(folder, m, _candidates(folder, m))
    best = chosen.tuples
    episodes = int(best.episode[-1]) + 1
    sessions = tuple(s for s in m.sessions if s.first_episode < episodes) or m.sessions[:1]
    note = f"{now()} repaired by timbrel verify --repair: kept {episodes} episodes from {chosen.source}"
    m = replace(m, sessions=sessions, notes=(*m.notes, note))
    m = rewrite(folder, m, best, m.formats)
    for fmt in m.formats:
        journal = folder / get_storage(fmt).journal
        journal.unlink(missing_ok=True)
    return m, f"{folder}: {note.split(': ', 1)[1]} ({len(best)} tuples); every format rewritten"
