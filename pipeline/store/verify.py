"""`timbrel verify` and `timbrel convert` (`repair.py` is `verify --repair`).

verify: the manifest is complete and of a known schema version; every data
file matches its size and SHA-256 (hashed again, whatever this process checked
before) and reads with the right columns and types; its tuples pass every
check of `checks.py` (episodes, ranges, actions, rewards, step limit, goals,
the manifest's counts, the task, agent and counts in the file's own
metadata); all formats hold identical tuples, or the differing rows are named.

convert: rebuild one format from another that passes the checks of an open
(`Dataset.arrays`), so a bad copy is never spread.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.store import checks
from pipeline.store.dataset import Dataset, open_dataset
from pipeline.store.formats.storage import get_storage
from pipeline.store.manifest import Manifest
from pipeline.store.schema import MANIFEST, DatasetError, TupleArrays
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
    m, path = ds.manifest, ds.file(fmt)
    what = f"{fmt}: checksum, schema, episodes, ranges, goals, metadata"
    try:
        t = ds.arrays(format=fmt, check=False)  # checked here, to name every problem with its fix
        meta = get_storage(fmt).meta(path)
    except DatasetError as exc:
        return Check(what, str(exc)), None
    problem = checks.copy_problem(t, meta, m)
    if problem:
        return Check(what, f"{path}: {problem}; run timbrel verify --repair {ds.path}"), None
    return Check(f"{what} ({m.episodes} episodes, {len(t)} tuples)"), t


def verify(path: Path) -> list[Check]:
    """Every check, in order; stops early only when the manifest itself is unusable."""
    ds = open_dataset(path, rehash=True)  # a verify hashes every file, trusting no earlier check
    lines = [Check(f"manifest: schema version {ds.manifest.schema_version}, complete")]
    read: dict[str, TupleArrays] = {}
    for fmt in ds.manifest.formats:
        check, t = _check_format(ds, fmt)
        lines.append(check)
        if t is not None:
            read[fmt] = t
    declared = checks.declared_counts_problem(ds.manifest)
    if declared:
        where = ds.path / MANIFEST
        lines.append(Check("manifest counts", f"{where}: {declared}; run timbrel verify --repair {ds.path}"))
    if len(read) > 1:
        (fa, a), *others = read.items()
        for fb, b in others:
            differ = checks.difference_problem(a, b)
            lines.append(
                Check(
                    f"{fa} and {fb} hold identical tuples",
                    f"{ds.path}: {fa} and {fb} tuples differ: {differ}; run timbrel verify --repair {ds.path}"
                    if differ
                    else "",
                )
            )
    return lines


def convert(path: Path, to: str) -> Manifest:
    """Rebuild the `to` format from another format of the dataset that passes the checks of an open."""
    get_storage(to)
    ds = open_dataset(path)
    sources = [f for f in ds.manifest.formats if f != to]
    if not sources:
        raise DatasetError(f"{path}: holds only {to}; there is no other format to convert from")
    t = ds.arrays(format=sources[0])  # checked: a copy that fails is refused, never spread
    if to in ds.manifest.formats:
        _keep_a_different_copy(ds, sources[0], to, t)
    return rewrite(ds.path, ds.manifest, t, (to,))


def _keep_a_different_copy(ds: Dataset, source: str, to: str, t: TupleArrays) -> None:
    """Refuse to overwrite a `to` copy that passes the checks too but holds other tuples."""
    try:
        other = ds.arrays(format=to)
    except DatasetError:
        return  # damaged: rebuilding it is what convert is for
    differ = checks.difference_problem(t, other)
    if differ:
        raise DatasetError(
            f"{ds.path}: its {source} and {to} files both pass the checks but {differ}; converting would "
            f"overwrite one with the other: run timbrel verify {ds.path}"
        )
