"""Background Parquet encoding: row groups written on a worker thread while episodes keep arriving.

`RowGroupWriter` owns the temporary Parquet file a `ParquetJournalWriter`
finalizes. Encoding a row group (pyarrow, which releases the GIL) runs on one
worker thread, and the SHA-256 of the bytes it wrote runs on another, so
neither holds up the recording loop, and the file needs no second read at
close for its checksum. Crash safety does not depend on this file: a killed
process leaves it without a footer, and recovery reads the journal instead.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

CHUNK = 1 << 20
"""Bytes read per hash update."""


class GrowingFileHash:
    """SHA-256 of a file being appended to, hashing each newly written range on its own thread."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.file = open(path, "rb", buffering=0)  # noqa: SIM115  (closed by hexdigest/close)
        self.digest = hashlib.sha256()
        self.done = 0
        self.view = memoryview(bytearray(CHUNK))
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="timbrel-sha256")
        self.jobs: list[Future[None]] = []

    def upto(self, size: int) -> None:
        """Hash the file up to byte `size` (already written), in the background."""
        self.jobs.append(self.pool.submit(self._hash, size))

    def _hash(self, size: int) -> None:
        """Hash bytes `done:size`, read in chunks into one reused buffer.

        Reading (a copy out of the page cache, GIL released) beats hashing through a map of the
        file, which page-faults every page of a just-written range and unmaps it again while the
        encoder runs on the other core: `convert` of 1M tuples went from 0.80x and 0.74x of a raw
        `write_table` to 0.88x and 0.83x (medians of 12 paired rounds, two runs).
        """
        fd = self.file.fileno()
        while self.done < size:
            n = os.preadv(fd, [self.view[: min(len(self.view), size - self.done)]], self.done)
            if n <= 0:
                raise OSError(f"{self.path}: ended at byte {self.done}, {size} were written")
            self.digest.update(self.view[:n])  # releases the GIL
            self.done += n

    def hexdigest(self, size: int) -> str:
        """The SHA-256 of the first `size` bytes (the whole file, once it is finished)."""
        self.upto(size)
        try:
            for job in self.jobs:
                job.result()
        finally:
            self.close()
        return self.digest.hexdigest()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.file.close()


class RowGroupWriter:
    """A Parquet file written one batch of whole row groups at a time, on a worker thread."""

    def __init__(self, path: Path, schema: pa.Schema, options: dict[str, Any], rows: int) -> None:
        self.path = path
        self.rows = rows
        self.sink = pa.OSFile(str(path), "wb")  # unbuffered: what `tell()` counts is in the file
        self.writer = pq.ParquetWriter(self.sink, schema, **options)
        self.hash = GrowingFileHash(path)
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="timbrel-parquet")
        self.pending: Future[None] | None = None

    def submit(self, table: pa.Table) -> None:
        """Encode `table` as row groups of `rows` rows (the last may be shorter) in the background.

        Waits for the previous table first, so at most two are held in memory
        and an encoding error surfaces at the next call.
        """
        self.wait()
        self.pending = self.pool.submit(self._encode, table)

    def wait(self) -> None:
        if self.pending is not None:
            pending, self.pending = self.pending, None
            pending.result()

    def _encode(self, table: pa.Table) -> None:
        for start in range(0, len(table), self.rows):
            group = table.slice(start, self.rows).combine_chunks()  # one chunk encodes fastest
            self.writer.write_table(group, row_group_size=self.rows)
            self.hash.upto(self.sink.tell())

    def finish(self, metadata: dict[str, str]) -> tuple[int, str]:
        """Add file key-value `metadata`, write the footer; returns the file's size and SHA-256."""
        self.wait()
        self.pool.shutdown()
        self.writer.add_key_value_metadata(metadata)
        self.writer.close()
        size = self.sink.tell()
        self.sink.close()
        return size, self.hash.hexdigest(size)

    def abort(self) -> None:
        """Stop, and delete the unfinished file (the journal keeps the data)."""
        with contextlib.suppress(Exception):  # aborting: the journal, not this file, keeps the data
            self.wait()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.hash.close()
        with contextlib.suppress(Exception):
            self.writer.close()
        self.sink.close()
        self.path.unlink(missing_ok=True)
