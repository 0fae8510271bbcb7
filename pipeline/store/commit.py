"""Putting rewritten data files in place: a failure changes nothing, a crash loses nothing.

A command that rewrites a dataset's files (`convert`, `verify --repair`,
`import`) first writes every new file whole as `NAME.tmp`, while the manifest
and the old files stay as they are; a failure then removes the `.tmp` files
and the dataset is as it was. `swap_in` then

1. replaces the manifest by the new one, marked incomplete, whose checksums
   are those of the new files: after a crash from here on, `verify --repair`
   finds each new file, as `NAME.tmp` or as `NAME`, proved by its checksum;
2. renames every old file aside to `NAME.old` (an immutable file refuses
   this: then every old file and the old manifest are put back, the `.tmp`
   files removed, and the command fails with the dataset as it was);
3. renames every `.tmp` file to its final name, writes the complete manifest
   and removes the `.old` files.

Renaming aside, not over, also keeps ext4 from flushing the new file and
freeing the old one on the critical path (`unlink.replace_file`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from pipeline.store.manifest import Manifest, write_manifest
from pipeline.store.schema import MANIFEST, DatasetError
from pipeline.store.unlink import unlink_later

LEFTOVER_SUFFIXES = (".tmp", ".old")
"""What a killed rewrite may leave beside a data file once the dataset is whole again."""


def unchanged(path: Path, exc: OSError, what: str) -> DatasetError:
    """The one line for a rewrite that could not write `path` and left the dataset as it was."""
    why = exc.strerror or str(exc)
    return DatasetError(
        f"{path}: cannot {what} ({why}); the dataset is unchanged: make the file and its folder writable "
        "(or move what is in the way) and run the command again"
    )


def remove_files(paths: Sequence[Path]) -> None:
    """Remove the regular files among `paths` (a folder in the way is not ours to remove)."""
    for path in paths:
        if path.is_file() or path.is_symlink():
            unlink_later(path)


def swap_in(folder: Path, manifest: Manifest, names: Sequence[str], previous: bytes | None) -> None:
    """Put the whole `NAME.tmp` file of every name in `names` in place and `manifest` with them.

    `previous` is the old manifest's text (None: the folder had none), put back if an old file cannot be
    moved; the `.tmp` files are removed then too.
    """
    staged = [folder / (n + ".tmp") for n in names]
    try:
        write_manifest(folder, replace(manifest, complete=False))
    except OSError as exc:
        remove_files(staged)
        raise unchanged(folder / MANIFEST, exc, "replace the manifest") from None
    moved: list[str] = []
    try:
        for name in names:
            if os.path.lexists(folder / name):
                os.rename(folder / name, folder / (name + ".old"))
                moved.append(name)
    except OSError as exc:
        for name in reversed(moved):
            os.rename(folder / (name + ".old"), folder / name)
        put_back(folder, previous)
        remove_files(staged)
        raise unchanged(Path(exc.filename or folder), exc, "replace it") from None
    for name in names:
        os.replace(folder / (name + ".tmp"), folder / name)
    write_manifest(folder, manifest)
    remove_files([folder / (n + ".old") for n in moved])


def put_back(folder: Path, previous: bytes | None) -> None:
    """Write the manifest text `previous` back (atomically); None: remove the manifest."""
    path = folder / MANIFEST
    if previous is None:
        path.unlink(missing_ok=True)
        return
    tmp = path.with_suffix(".json.tmp")
    tmp.write_bytes(previous)
    os.replace(tmp, path)


def read_previous(folder: Path) -> bytes | None:
    """The manifest's text as it is now (None: there is none), to put back after a failure."""
    with contextlib.suppress(FileNotFoundError):
        return (folder / MANIFEST).read_bytes()
    return None
