"""A SHA-256 beside every `.rrd` timbrel writes (`run.rrd.sha256`), checked wherever timbrel reads one.

    timbrel learn --rerun run.rrd ...   # writes run.rrd and run.rrd.sha256
    timbrel replay run.rrd --summary    # refuses run.rrd if it no longer matches run.rrd.sha256

A rerun recording holds no checksum of its own, so a flipped bit inside a
chunk reads back as other values. The side file is in `sha256sum` format
(`sha256sum -c run.rrd.sha256` checks it too). A recording without one (made
elsewhere, or the side file removed) is read unchecked.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.store.manifest import sha256


def checksum_file(path: Path) -> Path:
    """Where the checksum of recording `path` is kept."""
    return path.with_name(path.name + ".sha256")


def forget_checksum(path: Path) -> None:
    """Remove the checksum of a recording about to be rewritten (a half-written one has none)."""
    checksum_file(path).unlink(missing_ok=True)


def write_checksum(path: Path) -> None:
    """Write the recording's SHA-256 beside it."""
    checksum_file(path).write_text(f"{sha256(path)}  {path.name}\n")


def check_checksum(path: Path) -> None:
    """A `ValueError` if `path` no longer matches the checksum timbrel wrote beside it (none: no check)."""
    side = checksum_file(path)
    if not side.is_file():
        return
    expected = side.read_text(errors="replace").split(maxsplit=1)[:1]
    if expected != [sha256(path)]:
        raise ValueError(
            f"{path}: checksum mismatch with {side} (the recording changed since timbrel wrote it); "
            "write it again"
        )
