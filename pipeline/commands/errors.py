"""What `timbrel` does with errors and signals: a user's mistake or the machine's state is one line.

A command body raises `CliError` for a mistake it finds itself.
`pipeline.cli.main()` turns `CliError`, `ValueError` (which `DatasetError` and
pyarrow's `ArrowInvalid` are) and every `OSError` into one line on stderr and
exit status 2; anything else is a bug and keeps its traceback. SIGTERM is
handled like Ctrl-C (`Terminated` is a `KeyboardInterrupt`), so every command
cleans up the same way for both.
"""

from __future__ import annotations

import errno
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT)."""
TERMINATED = 143
"""Exit status after SIGTERM (128 + SIGTERM)."""


class CliError(Exception):
    """An error to show the user as one line, with a non-zero exit."""


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: unwinds like Ctrl-C, so whatever cleans up after one cleans up after both."""


HINTS: dict[int, str] = {
    errno.ENOSPC: "the disk is full: free some space, or write somewhere else",
    errno.EDQUOT: "the disk quota is used up: free some space, or write somewhere else",
    errno.EROFS: "a read-only file system: write somewhere else",
    errno.EACCES: "permission denied: choose a path you can write",
    errno.EPERM: "operation not permitted: choose a path you can write",
    errno.ENOTDIR: "a part of this path is a file, not a folder",
    errno.EISDIR: "this is a folder; a file was expected",
    errno.EEXIST: "this already exists",
    errno.ENOENT: "no such file or folder",
}
"""What to tell the user for the OS errors a wrong path or a full or read-only disk gives."""


def os_error_line(exc: OSError) -> str:
    """One line naming the path (both paths of a rename) and saying what is wrong."""
    if exc.filename is None:
        return str(exc)  # raised by our code with its own message, e.g. FileNotFoundError("x: ...")
    path = str(exc.filename) + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
    why = HINTS.get(exc.errno or 0) or exc.strerror or type(exc).__name__
    if exc.errno == errno.EEXIST and Path(exc.filename).is_file():
        why = "a file is in the way where a folder was expected"
    return f"{path}: {why}".replace("\n", " ")


def error_line(exc: BaseException) -> str:
    """The one line an expected error shows (newlines in its message folded)."""
    text = os_error_line(exc) if isinstance(exc, OSError) else str(exc)
    return " ".join(text.split("\n")).strip() or type(exc).__name__


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises `Terminated` in the main thread; the old handler comes back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
