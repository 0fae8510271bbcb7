"""One writer per dataset folder: an exclusive advisory lock on the folder itself, held while writing.

Two `timbrel record` runs into the same `--out` (or a `verify --repair` while
a recording is still going) would interleave their journals and leave a
folder that checks out but holds neither run. A writer therefore takes
`flock(LOCK_EX | LOCK_NB)` on the folder's own descriptor before it touches a
file, and a second writer is refused at once with a one-line error. The lock
leaves no file behind, and the kernel drops it when the process dies, so a
`kill -9` never leaves a folder locked. Readers do not lock: they refuse an
incomplete folder by its manifest. On a system without `fcntl` (Windows)
there is no lock.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType

from pipeline.store.schema import DatasetError

try:
    import fcntl
except ImportError:  # pragma: no cover  (Windows)
    fcntl = None  # type: ignore[assignment]


class FolderLock:
    """`with FolderLock(folder, "record into it"):` holds the folder's write lock (creating the folder)."""

    def __init__(self, folder: Path, doing: str = "write to it") -> None:
        self.folder = Path(folder)
        self.doing = doing
        self._fd: int | None = None
        self.created: Path | None = None
        """The outermost folder `acquire` made (the folder itself or an ancestor); None if it existed."""

    def acquire(self) -> FolderLock:
        if self._fd is not None:
            return self
        if self.folder.exists() and not self.folder.is_dir():
            raise DatasetError(f"{self.folder}: exists and is not a folder; choose another folder")
        missing = [p for p in (self.folder, *self.folder.parents) if not p.exists()]
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self.created = missing[-1] if missing else None
            fd = os.open(self.folder, os.O_RDONLY)
        except OSError as exc:
            raise DatasetError(
                f"{self.folder}: cannot {self.doing} ({exc.strerror}); choose another folder"
            ) from None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise DatasetError(
                    f"{self.folder}: another process is writing this dataset; wait for it to finish "
                    f"before you {self.doing}, or choose another folder"
                ) from None
        self._fd = fd
        return self

    def remove_created(self) -> None:
        """Remove the folders `acquire` made, innermost first, as far as they are empty (after a command
        that failed before it wrote anything that must stay)."""
        if self.created is None:
            return
        for folder in (self.folder, *self.folder.parents):
            try:
                folder.rmdir()
            except OSError:
                return  # not empty: something else lives here now
            if folder == self.created:
                self.created = None
                return

    def release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # closing the descriptor drops the lock

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()
