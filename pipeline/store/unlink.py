"""Removing a big file without waiting for the kernel to free it.

Unlinking a file only removes its name; the kernel frees its pages and blocks
when the last reference goes, and that is what costs, on the writer's
critical path, for a big file just written (docs/performance.md).
`unlink_later` keeps a descriptor open across the unlink, so the name is gone
at once (a new file may take it) and the freeing happens when a daemon thread
closes the descriptor. If the process ends first, the kernel closes it:
nothing is left behind either way.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

SMALL = 1 << 20
"""Files below this size (a manifest) are freed on the spot: a thread would cost more."""


def _hold(path: Path) -> int | None:
    """A descriptor of `path` that keeps its storage alive, or None if it cannot be opened."""
    try:
        return os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:  # missing, unreadable, a symlink
        return None


def _close_later(fd: int | None) -> None:
    if fd is None:
        return
    if os.fstat(fd).st_size < SMALL:
        os.close(fd)
    else:
        threading.Thread(target=os.close, args=(fd,), name="timbrel-unlink", daemon=True).start()


def unlink_later(path: Path) -> None:
    """Remove `path` now (it may be missing) and free its storage on another thread."""
    fd = _hold(path)
    try:
        path.unlink(missing_ok=True)
    finally:
        _close_later(fd)


def replace_file(src: Path, dst: Path) -> None:
    """Move `src` to `dst`, first removing any old `dst` with `unlink_later`.

    Not one atomic `os.replace`, on purpose: renaming over an existing file
    makes ext4 (`auto_da_alloc`) start writing the new file out at once, and
    frees the old one on the spot, 16-18 ms for a Parquet file of 1,000,000
    tuples, where the plain rename costs 0.1 ms. For a moment there is no
    `dst`, which the store allows because it only finalizes data files while
    the manifest says `complete: false`, and a crash in that moment leaves
    `src` whole: `timbrel verify --repair` reads the journals and the `.tmp`
    files too (`repair._candidates`). A rewrite of a whole dataset renames the
    old file aside instead, so that it can put it back (`commit.swap_in`).
    """
    unlink_later(dst)
    os.replace(src, dst)
