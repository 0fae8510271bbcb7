"""Files the store removes or replaces lose their name at once and their storage soon after."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

from pipeline.store import unlink
from pipeline.store.unlink import replace_file, unlink_later


def _deleted_files_held() -> list[str]:
    """Targets of this process's descriptors that point at deleted files."""
    held = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.endswith(" (deleted)"):
            held.append(target)
    return held


def _settle(timeout: float = 5.0) -> None:
    """Wait for the threads that close held descriptors."""
    end = time.monotonic() + timeout
    for t in threading.enumerate():
        if t.name == "timbrel-unlink":
            t.join(max(0.0, end - time.monotonic()))


def _held(path: Path) -> list[str]:
    return [t for t in _deleted_files_held() if t.startswith(str(path))]


def test_unlink_later_frees_the_name_at_once_and_the_file_after(tmp_path: Path) -> None:
    path = tmp_path / "tuples.parquet"
    path.write_bytes(b"x" * 2 * unlink.SMALL)  # freed on a thread
    unlink_later(path)
    assert not path.exists()
    path.write_bytes(b"new")  # the name is free for the next file at once
    _settle()
    assert path.read_bytes() == b"new"
    assert _held(tmp_path) == []  # the old file's descriptor was closed: its storage is freed


def test_replace_file_is_a_replace_that_closes_what_it_held(tmp_path: Path) -> None:
    src, dst = tmp_path / "tuples.parquet.tmp", tmp_path / "tuples.parquet"
    src.write_bytes(b"new")
    dst.write_bytes(b"old" * unlink.SMALL)
    old_inode = dst.stat().st_ino
    replace_file(src, dst)
    assert not src.exists()
    assert dst.read_bytes() == b"new"
    assert dst.stat().st_ino != old_inode
    _settle()
    assert _held(tmp_path) == []


def test_missing_files_and_symlinks(tmp_path: Path) -> None:
    unlink_later(tmp_path / "absent")  # nothing to remove is not an error
    src, dst = tmp_path / "a", tmp_path / "b"
    src.write_bytes(b"a")
    replace_file(src, dst)  # nothing to replace
    assert dst.read_bytes() == b"a"
    target, link = tmp_path / "target", tmp_path / "link"
    target.write_bytes(b"kept")
    link.symlink_to(target)
    unlink_later(link)  # the link goes, not what it points to
    assert not link.is_symlink()
    assert target.read_bytes() == b"kept"
