"""Open, verify and read back `.rrd` recordings with the rerun CLI and reader shipped with rerun-sdk.

timbrel replay run.rrd          # the native viewer (needs a display and a GPU or llvmpipe)
timbrel replay run.rrd --web    # serve the web viewer on http://127.0.0.1:PORT
timbrel replay run.rrd --summary
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core import files
from replay.checksum import check_checksum


def rerun_binary() -> Path:
    """The `rerun` executable installed with rerun-sdk (the `rerun_cli` package)."""
    import rerun_cli

    return Path(rerun_cli.__file__).parent / "rerun"


def check_recording(path: str | Path) -> Path:
    """`path` as a Path, or a clear error if it is not an existing `.rrd` file."""
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(
            f"{path}: not a rerun recording (expected a .rrd file, or a dataset folder with --out)"
        )
    found = files.kind(path)
    if found == "missing":
        raise FileNotFoundError(
            f"{path}: no such recording; write one with `timbrel replay DATASET --out {path}`"
        )
    if found != "a file":
        raise ValueError(f"{path}: {found}, not a rerun recording file; pass a .rrd file")
    check_checksum(path)
    return path


def viewer_command(path: str | Path, web: bool = False, port: int = 9090) -> list[str]:
    """The command line that shows `path`: the native viewer, or the web viewer served on localhost."""
    if not web:
        return [str(rerun_binary()), str(path)]
    return [
        str(rerun_binary()),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(port),
        "--port",
        str(port + 1),
        str(path),
    ]


def open_viewer(path: str | Path, web: bool = False, port: int = 9090) -> int:
    """Show the recording until the viewer (or the server, on Ctrl-C) exits; returns its exit code."""
    path = check_recording(path)
    if web:
        print(f"serving the rerun web viewer for {path} at http://127.0.0.1:{port} (Ctrl-C stops it)")
    return subprocess.call(viewer_command(path, web, port))


def verify(path: str | Path) -> None:
    """Run `rerun rrd verify` on the recording; a `ValueError` with its output when it fails."""
    path = check_recording(path)
    out = subprocess.run(
        [str(rerun_binary()), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    if out.returncode != 0:
        raise ValueError(f"{path}: rerun rrd verify failed: {out.stderr.strip()[-500:]}")


@dataclass(frozen=True)
class RecordingSummary:
    """What a recording holds, read back with rerun's own reader (`rerun.chunk.RrdReader`)."""

    application_id: str
    """The application id the recording was written with."""
    rows: dict[str, int]
    """Number of rows logged on a timeline, per entity path (0: static data only)."""
    episodes: int
    """Distinct values of the `episode` timeline."""
    steps: int
    """Distinct values of the `step` timeline."""


@contextlib.contextmanager
def _no_native_stderr() -> Iterator[None]:
    """Silence file descriptor 2 for a moment: rerun's native reader logs the truncation we report."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _open_reader(path: Path) -> tuple[Any, list[Any]]:
    """rerun's reader on `path` and its recordings; a `ValueError` for an unreadable or truncated file."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings(record=True) as caught, _no_native_stderr():
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            recordings = reader.recordings()
        except (RuntimeError, OSError, ValueError) as exc:
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"{path}: not a readable rerun recording ({reason})") from None
    if any("truncated" in str(w.message) or "no footer" in str(w.message) for w in caught):
        raise ValueError(
            f"{path}: truncated recording (no footer: its writer was stopped or the file was cut short); "
            "write it again"
        )
    if not recordings:
        raise ValueError(f"{path}: the file holds no recording")
    return reader, recordings


def read_summary(path: str | Path) -> RecordingSummary:
    """Read the recording's chunks back and count rows, episodes and steps (a truncated file is refused)."""
    path = check_recording(path)
    reader, recordings = _open_reader(path)
    rows: Counter[str] = Counter()
    times: dict[str, set[int]] = {"episode": set(), "step": set()}
    try:
        for chunk in reader.stream(store=recordings[0]):
            rows[chunk.entity_path] += 0 if chunk.is_static else chunk.num_rows
            batch = chunk.to_record_batch()
            for timeline, seen in times.items():
                if timeline in chunk.timeline_names:
                    seen.update(np.asarray(batch.column(timeline).cast("int64")).tolist())
    except RuntimeError as exc:
        raise ValueError(f"{path}: not a readable rerun recording ({exc})") from None
    return RecordingSummary(
        recordings[0].application_id, dict(rows), len(times["episode"]), len(times["step"])
    )


def format_summary(path: str | Path, summary: RecordingSummary) -> str:
    lines = [
        f"{path}: application {summary.application_id!r}, {summary.episodes} episodes, {summary.steps} steps",
        *(
            f"  {entity:<32} {n:>8} rows" if n else f"  {entity:<32}   static"
            for entity, n in sorted(summary.rows.items())
        ),
    ]
    return "\n".join(lines)
