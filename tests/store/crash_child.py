"""The child side of the crash matrix: one `timbrel` command that kills itself (`SIGKILL`) at event N.

    python -m tests.store.crash_child '{"argv": [...], "watch": "DIR", "kill_at": 12, "events": "FILE"}'

An event is one write call to a file under `watch` (Python's `open`, `io.open` and pyarrow's `OSFile`,
which the journals, the Parquet and MCAP files and the manifest are written through), or one rename or
removal of a path under it. At event `kill_at`, a write puts only the first half of its bytes in the file
and the process is killed, as a power cut between two writes of the kernel would leave it; a rename or
removal is killed before it happens. Without `kill_at` the command runs to its end and the number of
events it made is written to `events`. Nothing of this is in the product: it is installed here, in the
child, before the command line's `main` runs.
"""

from __future__ import annotations

import builtins
import io
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

_LOCK = threading.Lock()


class Faults:
    """Counts the events under one folder and kills the process at one of them."""

    def __init__(self, watch: Path, kill_at: int | None) -> None:
        self.watch = str(watch.absolute())
        self.kill_at = kill_at
        self.events = 0

    def watched(self, path: Any) -> bool:
        try:
            return os.path.abspath(os.fspath(path)).startswith(self.watch)
        except TypeError:  # a file descriptor
            return False

    def event(self) -> bool:
        """Count one event; True if the process must die at it."""
        with _LOCK:
            self.events += 1
            return self.events == self.kill_at

    @staticmethod
    def die() -> None:
        os.kill(os.getpid(), signal.SIGKILL)


class CountingFile(io.RawIOBase):
    """A file opened for writing whose every write is an event."""

    def __init__(self, raw: Any, faults: Faults) -> None:
        self.raw = raw
        self.faults = faults

    def writable(self) -> bool:
        return True

    def readable(self) -> bool:
        return False

    def seekable(self) -> bool:
        return self.raw.seekable()

    def write(self, data: Any) -> int:
        view = memoryview(data).cast("B")
        if self.faults.event():
            self.raw.write(view[: len(view) // 2])
            self.raw.flush()
            self.faults.die()
        return self.raw.write(view)

    def tell(self) -> int:
        return self.raw.tell()

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.raw.seek(offset, whence)

    def flush(self) -> None:
        self.raw.flush()

    def fileno(self) -> int:
        return self.raw.fileno()

    def close(self) -> None:
        if not self.closed:
            super().close()  # flushes first
            self.raw.close()


def install(faults: Faults) -> None:
    """Route every write, rename and removal under `faults.watch` through `faults`."""
    import pyarrow as pa

    real_open, real_osfile = builtins.open, pa.OSFile

    def counted_open(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if not faults.watched(file) or not any(c in mode for c in "wax+"):
            return real_open(file, mode, *args, **kwargs)
        options = {**dict(zip(("buffering", "encoding", "errors", "newline"), args, strict=False)), **kwargs}
        raw = CountingFile(real_open(file, mode.replace("t", "") + ("" if "b" in mode else "b"), 0), faults)
        if "b" in mode:
            return raw if options.get("buffering", -1) == 0 else io.BufferedWriter(raw)
        encoding = options.get("encoding") or "utf-8"
        buffered = io.BufferedWriter(raw)
        return io.TextIOWrapper(buffered, encoding, options.get("errors"), options.get("newline"))

    def counted_osfile(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if not faults.watched(path) or mode == "r":
            return real_osfile(path, mode, *args, **kwargs)
        return pa.PythonFile(CountingFile(real_open(path, "wb", 0), faults), mode="w")

    builtins.open = io.open = counted_open
    pa.OSFile = counted_osfile
    for name in ("replace", "rename", "unlink", "rmdir", "remove"):
        _count_calls(os, name, faults)


def _count_calls(module: Any, name: str, faults: Faults) -> None:
    real = getattr(module, name)

    def counted(path: Any, *args: Any, **kwargs: Any) -> Any:
        if faults.watched(path) and faults.event():
            faults.die()
        return real(path, *args, **kwargs)

    setattr(module, name, counted)


def main() -> int:
    spec = json.loads(sys.argv[1])
    faults = Faults(Path(spec["watch"]), spec.get("kill_at"))
    install(faults)
    from pipeline import cli

    code = cli.main(spec["argv"])
    if spec.get("events"):
        builtins_open = io.FileIO  # unwatched: the count goes beside, not under, the watched folder
        with builtins_open(spec["events"], "w") as f:
            f.write(str(faults.events).encode())
    return code


if __name__ == "__main__":
    sys.exit(main())
