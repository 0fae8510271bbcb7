"""SHA-256 of data files, verified once per file version and process, then trusted while its stamp holds.

`open_dataset(...).arrays()` must never return tuples from a file that no
longer matches the manifest, but hashing the whole file at every read costs
as much as decoding it. So a successful check is remembered, in this process
only, with the file's stamp: size, mtime, ctime, inode and device. Any write
through the file system changes mtime and ctime (ctime cannot be set back,
not even by `touch`), and a replaced file has another inode, so a changed
file is hashed again; `timbrel verify` always hashes (`rehash=True`).

The content checks of a whole read (`checks.py`) are remembered the same way,
with what they were checked against (task, agent, counts), so that reading an
unchanged, already checked file again costs neither a hash nor a check.

Limits, as with git's index: a change the stamp cannot show (bit rot on the
disk, a raw device write) is found only by `timbrel verify`. And a file
changed less than `RACY_NS` before it was hashed is not remembered, since a
second change within the same timestamp tick would leave the stamp unchanged.
"""

from __future__ import annotations

import os
import time
from collections.abc import Hashable
from dataclasses import dataclass
from pathlib import Path

from pipeline.store.manifest import sha256

RACY_NS = 2_000_000_000
"""A file changed this recently (2 s, the coarsest common timestamp resolution, FAT's) is not remembered."""


@dataclass(frozen=True)
class FileStamp:
    """What identifies one version of a file without reading it."""

    size: int
    """Bytes."""
    mtime_ns: int
    """Last content change."""
    ctime_ns: int
    """Last content or metadata change (cannot be set by the user)."""
    inode: int
    """Inode number: another file renamed over this path has another."""
    device: int
    """Device of the inode."""

    @staticmethod
    def of(path: Path) -> FileStamp:
        st = os.stat(path)
        return FileStamp(st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)


_VERIFIED: dict[Path, tuple[FileStamp, str]] = {}
"""Absolute path -> (stamp, SHA-256) of the last successful check in this process."""


def matches(path: Path, expected: str, rehash: bool = False) -> bool:
    """Whether `path` hashes to `expected`; without `rehash`, a remembered check of this version counts."""
    key = path.absolute()
    stamp = FileStamp.of(path)
    if not rehash and _VERIFIED.get(key) == (stamp, expected):
        return True
    started = time.time_ns()
    ok = sha256(path) == expected
    settled = max(stamp.mtime_ns, stamp.ctime_ns) < started - RACY_NS
    if ok and settled and FileStamp.of(path) == stamp:
        _VERIFIED[key] = (stamp, expected)
    else:
        _VERIFIED.pop(key, None)
    return ok


def is_remembered(path: Path, expected: str) -> bool:
    """Whether a read of `path` now would skip hashing (for `timbrel bench store` and tests)."""
    return _VERIFIED.get(path.absolute()) == (FileStamp.of(path), expected)


_CHECKED: dict[Path, tuple[FileStamp, str, Hashable]] = {}
"""Absolute path -> (stamp, SHA-256, what) of the last file version whose tuples passed the content checks
against `what` (the manifest facts they were checked against)."""


def remember_checked(path: Path, expected: str, what: Hashable) -> None:
    """Remember that this version of `path` passed the content checks against `what`; only a version whose
    checksum is remembered counts (so the same limits hold)."""
    if is_remembered(path, expected):
        _CHECKED[path.absolute()] = (FileStamp.of(path), expected, what)


def was_checked(path: Path, expected: str, what: Hashable) -> bool:
    """Whether this version of `path` passed the content checks against `what` in this process."""
    return is_remembered(path, expected) and _CHECKED.get(path.absolute()) == (
        FileStamp.of(path),
        expected,
        what,
    )


def forget() -> None:
    """Drop every remembered check (the next read of each file hashes and checks it again)."""
    _VERIFIED.clear()
    _CHECKED.clear()
