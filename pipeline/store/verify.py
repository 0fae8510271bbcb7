"""`timbrel verify`, `verify --repair` and `timbrel convert`.

verify: the manifest is complete and of a known schema version; every data
file matches its size and SHA-256 (hashed again, whatever this process checked
before); every format reads with the right columns
and types; within every episode steps count up, `next_state` of step t equals
`state` of step t+1, only the last step ends the episode; the episode lengths
and goals equal the manifest's; all formats hold identical tuples.

repair: after a crash (journals, `complete: false`) or damage (a truncated or
altered file), rebuild every format from the source that kept the most whole
episodes, and write a complete manifest that notes the repair.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from pipeline.store.dataset import Dataset, open_dataset
from pipeline.store.manifest import Manifest, now, read_manifest
from pipeline.store.schema import DatasetError, TupleArrays, check_structure
from pipeline.store.storage import get_storage
from pipeline.store.writer import rewrite


@dataclass(frozen=True)
class Check:
    """One line of `timbrel verify`."""

    what: str
    """What was checked."""
    problem: str = ""
    """Empty when it passed, else what is wrong."""

    @property
    def ok(self) -> bool:
        return not self.problem


def _check_format(ds: Dataset, fmt: str) -> tuple[Check, TupleArrays | None]:
    m = ds.manifest
    what = f"{fmt}: checksum, schema, episodes"
    try:
        t = ds.arrays(format=fmt)
        index = check_structure(t, ds.file(fmt))
    except DatasetError as exc:
        return Check(what, str(exc)), None
    lengths = tuple(int(n) for n in index.length)
    if lengths != m.episode_lengths:
        bad = next(
            (i for i, (a, b) in enumerate(zip(lengths, m.episode_lengths, strict=False)) if a != b),
            min(len(lengths), len(m.episode_lengths)),
        )
        return Check(
            what,
            f"{ds.file(fmt)}: episode {bad} lengths differ from the manifest "
            f"({len(lengths)} episodes in the file, {m.episodes} in the manifest); "
            f"run timbrel verify --repair {ds.path}",
        ), None
    if tuple(bool(g) for g in index.goal) != m.episode_goals:
        return Check(
            what, f"{ds.file(fmt)}: goals differ from the manifest; run timbrel verify --repair"
        ), None
    return Check(f"{what} ({m.episodes} episodes, {len(t)} tuples)"), t


def verify(path: Path) -> list[Check]:
    """Every check, in order; stops early only when the manifest itself is unusable."""
    ds = open_dataset(path, rehash=True)  # a verify hashes every file, trusting no earlier check
    checks = [Check(f"manifest: schema version {ds.manifest.schema_version}, complete")]
    read: dict[str, TupleArrays] = {}
    for fmt in ds.manifest.formats:
        check, t = _check_format(ds, fmt)
        checks.append(check)
        if t is not None:
            read[fmt] = t
    if len(read) > 1:
        (fa, a), *others = read.items()
        for fb, b in others:
            same = a.equals(b)
            checks.append(
                Check(
                    f"{fa} and {fb} hold identical tuples",
                    "" if same else f"{ds.path}: {fa} and {fb} tuples differ; run timbrel verify --repair",
                )
            )
    return checks


@dataclass(frozen=True)
class _Candidate:
    """A copy of the tuples that survived in one file."""

    source: str
    """Format and file name."""
    tuples: TupleArrays
    """Its whole, valid episodes."""
    trust: int
    """2: a final file matching its checksum; 1: a journal or `.tmp` file; 0: a final file that no longer
    matches."""

    def rank(self) -> tuple[bool, int, int, bool]:
        """Unaltered copies first, then the most tuples, then the most trusted, then Parquet."""
        return (self.trust > 0, len(self.tuples), self.trust, self.source.startswith("parquet"))


def _candidates(folder: Path, m: Manifest) -> list[_Candidate]:
    """Whole, valid episodes from every file a format may have left (final, journal, `.tmp`)."""
    found = []
    ds = Dataset(folder, m, rehash=True)
    for fmt in m.formats:
        storage = get_storage(fmt)
        # A `.tmp` file is the copy being finalized; `unlink.replace_file` may have removed the
        # final file it replaces just before a crash.
        for name, trust in ((storage.filename, 2), (storage.journal, 1), (storage.filename + ".tmp", 1)):
            path = folder / name
            if not path.is_file():
                continue
            if trust == 2:
                try:
                    ds.check_file(fmt)
                except DatasetError:
                    trust = 0  # changed since it was written: use it only if nothing else survives
            t = storage.recover(path, m.task)
            try:
                check_structure(t, path)
            except DatasetError:
                continue
            found.append(_Candidate(f"{fmt} {name}", t, trust))
    return found


def repair(path: Path) -> tuple[Manifest, str]:
    """Rebuild the dataset from its best surviving copy; returns the new manifest and what was done."""
    folder = Path(path)
    m = read_manifest(folder)
    if m.complete and all(c.ok for c in verify(folder)):
        return m, f"{folder}: nothing to repair ({m.episodes} episodes, {m.transitions} tuples)"
    found = _candidates(folder, m)
    if not found or max(len(c.tuples) for c in found) == 0:
        raise DatasetError(
            f"{folder}: no finished episode survives in any file; record it again with timbrel record "
            f"--overwrite --out {folder}"
        )
    chosen = max(found, key=_Candidate.rank)
    source, best = chosen.source, chosen.tuples
    episodes = int(best.episode[-1]) + 1
    sessions = tuple(s for s in m.sessions if s.first_episode < episodes) or m.sessions[:1]
    note = f"{now()} repaired by timbrel verify --repair: kept {episodes} episodes from {source}"
    m = replace(m, sessions=sessions, notes=(*m.notes, note))
    m = rewrite(folder, m, best, m.formats)
    for fmt in m.formats:
        journal = folder / get_storage(fmt).journal
        journal.unlink(missing_ok=True)
    return m, f"{folder}: {note.split(': ', 1)[1]} ({len(best)} tuples); every format rewritten"


def convert(path: Path, to: str) -> Manifest:
    """Rebuild the `to` format from another format of the dataset."""
    get_storage(to)
    ds = open_dataset(path)
    sources = [f for f in ds.manifest.formats if f != to]
    if not sources:
        raise DatasetError(f"{path}: holds only {to}; there is no other format to convert from")
    t = ds.arrays(format=sources[0])
    return rewrite(ds.path, ds.manifest, t, (to,))
