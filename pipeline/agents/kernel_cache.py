"""Where the agents' compiled numba kernels are cached: a folder per version of their sources.

Numba checks a cached kernel against the stamp of its own source file only.
A kernel that calls kernels of other modules (`acting.q_at` calls
`buckets.bucket_nearest_first`, which calls `averager.cutoff`) has them
compiled into its cached machine code, so after an edit to `buckets.py` it
silently keeps running the old search until `acting.py` changes too. Keying
the cache folder by a hash of every source file of this package makes any
edit start from a fresh cache (a few seconds of compiling, once).

The folders are `numba-<hash>` under the package's `__pycache__` (or, if
that is not writable, `~/.cache/timbrel/`), under `NUMBA_CACHE_DIR` if the
user set one; folders of other versions unused for `KEEP_DAYS` are deleted.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numba

KEEP_DAYS = 7
"""Cache folders of other source versions untouched for this long are removed."""


def sources_digest(folder: Path) -> str:
    """SHA-256 (12 hex digits) over the relative paths and bytes of the `.py` files under `folder`."""
    h = hashlib.sha256()
    for path in sorted(folder.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        h.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def _base() -> Path:
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user)
    here = Path(__file__).parent / "__pycache__"
    with contextlib.suppress(OSError):
        here.mkdir(exist_ok=True)
    if os.access(here, os.W_OK):
        return here
    return Path.home() / ".cache" / "timbrel"


def _prune(base: Path, keep: Path) -> None:
    """Delete other versions' folders not used for KEEP_DAYS (another checkout may still use recent ones)."""
    cutoff = time.time() - KEEP_DAYS * 86400
    for old in base.glob("numba-*"):
        with contextlib.suppress(OSError):
            if old != keep and old.is_dir() and old.stat().st_mtime < cutoff:
                shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def keyed_numba_cache(sources: Path | None = None) -> Iterator[Path | None]:
    """Kernels defined inside this block cache in the folder of this version of `sources` (default: here).

    Numba picks a kernel's cache folder when the kernel is defined, so the
    agents' modules are imported inside the block; other numba users in the
    process keep the setting they had.
    """
    base = _base()
    folder = base / f"numba-{sources_digest(sources or Path(__file__).parent)}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)  # marks it used, for _prune
    except OSError:  # nowhere to write: numba's own choice (it caches where it can, or not at all)
        yield None
        return
    _prune(base, folder)
    config: Any = numba.config  # its settings are set at run time: mypy does not see them
    before = config.CACHE_DIR
    config.CACHE_DIR = str(folder)
    try:
        yield folder
    finally:
        config.CACHE_DIR = before
