"""Parquet storage: one `tuples.parquet` any Parquet reader (pyarrow, DuckDB, polars) opens.

Columns: `episode` int32, `step` int32, `state` fixed_size_list<double>[d],
`action` int8, `reward` double, `next_state` fixed_size_list<double>[d],
`terminated` bool, `truncated` bool. The task, its variable and action names
and the agent are in the Arrow schema's metadata (`pq.read_schema(path).metadata`);
the manifest summary, known only at close, is in the file's key-value metadata
(`pq.read_metadata(path).metadata`, DuckDB's `parquet_kv_metadata`).

Crash safety. A Parquet footer is only written when the file is closed, so a
Parquet file cut by `kill -9` is unreadable. While recording, the writer
therefore streams each finished episode as one record batch into an Arrow IPC
stream, `tuples.parquet.journal`, and flushes it to the OS; a killed stream is
readable up to its last whole batch, and `timbrel verify --repair` rebuilds
the dataset from it. Each `write_episodes` call (one episode when recording)
is one batch, so a batch is either whole on disk or dropped by the recovery.

The Parquet file itself is written alongside, as `tuples.parquet.tmp`: the
episodes are buffered into row groups of `ROW_GROUP_ROWS` rows, each encoded
on a worker thread (`row_groups.py`) as soon as it fills, so that `close()`
only encodes the last group, writes the footer and renames the file; the
SHA-256 is computed from the bytes as they are written. A crash leaves the
`.tmp` file without a footer, and the journal is the copy that counts; a
`.tmp` file with its footer is whole, and `verify --repair` reads it too (the
old final file is removed just before the rename, `unlink.replace_file`).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import files
from pipeline.store.formats.row_groups import RowGroupWriter
from pipeline.store.formats.storage import FileInfo, FileMeta, register_storage
from pipeline.store.manifest import FileEntry
from pipeline.store.schema import COLUMNS, DatasetError, EpisodeIndex, TupleArrays, empty_tuples
from pipeline.store.unlink import replace_file, unlink_later
from pipeline.tasks.spec import TaskSpec

ROW_GROUP_ROWS = 1 << 17
"""Rows per row group (131,072: 6.7 MB of a 2-D task). Small enough that recording encodes groups as it
goes and `read_rows` reads little; large enough that a full read is a few groups (one copy to join them)."""
WRITE_OPTIONS: dict[str, Any] = {
    "compression": "snappy",
    "use_dictionary": ["episode", "step", "action", "reward"],
    "write_statistics": True,
}
"""`pq.ParquetWriter` options (pyarrow's defaults, except that the states, nearly all distinct, are not
dictionary encoded: pyarrow would try and fall back to plain). `timbrel bench store` gives its raw
`write_table` baseline the same options and row group size."""


@cache
def arrow_schema(n_dims: int) -> pa.Schema:
    vec = pa.list_(pa.float64(), n_dims)
    types = [pa.int32(), pa.int32(), vec, pa.int8(), pa.float64(), vec, pa.bool_(), pa.bool_()]
    return pa.schema([pa.field(n, t, nullable=False) for n, t in zip(COLUMNS, types, strict=True)])


def to_batch(t: TupleArrays) -> pa.RecordBatch:
    """Zero-copy for the numeric columns (bools are bit-packed, so they are copied)."""
    d = t.n_dims
    arrays = [
        pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), d) if v.ndim == 2 else pa.array(v)
        for v in t.columns().values()
    ]
    return pa.RecordBatch.from_arrays(arrays, schema=arrow_schema(d))


def to_table(t: TupleArrays) -> pa.Table:
    return pa.Table.from_batches([to_batch(t)])


def _column(col: pa.ChunkedArray, n_dims: int) -> np.ndarray:
    arr = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    if pa.types.is_fixed_size_list(arr.type):
        flat = arr.values[arr.offset * n_dims : (arr.offset + len(arr)) * n_dims]
        return flat.to_numpy(zero_copy_only=False).reshape(len(arr), n_dims)
    return arr.to_numpy(zero_copy_only=False)


def from_table(table: pa.Table, n_dims: int) -> TupleArrays:
    """Columns to NumPy, zero-copy for the numeric columns of a single-chunk table."""
    return TupleArrays(**{name: _column(table.column(name), n_dims) for name in COLUMNS})


def check_schema(schema: pa.Schema, n_dims: int, path: Path) -> None:
    expected = arrow_schema(n_dims)
    if schema.names != expected.names:
        raise DatasetError(
            f"{path}: columns are {', '.join(schema.names)}; expected {', '.join(expected.names)}; "
            f"not written by timbrel: rebuild it with timbrel convert {path.parent} --to parquet"
        )
    for field in expected:
        got = schema.field(field.name).type
        if not got.equals(field.type):
            raise DatasetError(
                f"{path}: column {field.name!r} has type {got}, expected {field.type}; "
                f"rebuild it with timbrel convert {path.parent} --to parquet"
            )


def file_metadata(info: FileInfo) -> dict[str, str]:
    return {
        "timbrel.task": json.dumps(info.task.to_dict()),
        "timbrel.variables": json.dumps(list(info.task.variable_names)),
        "timbrel.actions": json.dumps(list(info.task.action_names)),
        "timbrel.agent": info.agent,
        **extra_metadata(info),
    }


def extra_metadata(info: FileInfo) -> dict[str, str]:
    return {f"timbrel.{k}": json.dumps(v) for k, v in info.extra.items()}


class IpcJournal:
    """The crash journal: one Arrow IPC record batch per write call, flushed to the OS at once."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self.path = path
        # Buffered, so that a batch reaches the OS in one write at its flush, not one per buffer.
        self.sink = pa.BufferedOutputStream(pa.OSFile(str(path), "wb"), buffer_size=1 << 20)
        self.stream = pa.ipc.new_stream(self.sink, schema)

    def append(self, batch: pa.RecordBatch) -> None:
        self.stream.write_batch(batch)  # one batch: whole on disk or dropped by the recovery
        self.sink.flush()

    def close(self) -> None:
        if not self.sink.closed:
            self.stream.close()
            self.sink.close()


class ParquetJournalWriter:
    """Streams episodes into the Arrow IPC journal and, in row groups, into the Parquet file."""

    def __init__(self, folder: Path, info: FileInfo, filename: str, journal: str | None) -> None:
        self.final = folder / filename
        self.n_dims = info.task.n_dims
        self.schema = arrow_schema(self.n_dims)
        journal_schema = self.schema.with_metadata(file_metadata(info))  # the journal names its task too
        self.journal = None if journal is None else IpcJournal(folder / journal, journal_schema)
        self.groups = RowGroupWriter(
            folder / (filename + ".tmp"),
            self.schema.with_metadata(file_metadata(info)),
            WRITE_OPTIONS,
            ROW_GROUP_ROWS,
        )
        self.buffered: list[pa.RecordBatch] = []
        self.rows = 0
        self.closed = False

    def write_episodes(self, tuples: TupleArrays, index: EpisodeIndex) -> None:
        """Journal the tuples as one batch and buffer them for the Parquet file.

        Nothing kept refers to the caller's arrays once this returns (they may be reused): a
        small call (an episode) is copied; a large one (a bulk write) is encoded whole before
        returning, while its journal batch is written, its last row group shorter (as
        `write_table` leaves it), so that `close()` has nothing left to encode.
        """
        large = len(tuples) >= ROW_GROUP_ROWS
        batch = to_batch(tuples if large else tuples.copy())
        self.buffered.append(batch)
        self.rows += batch.num_rows
        if large or self.rows >= ROW_GROUP_ROWS:
            self._submit_groups(final=large)  # encodes on a worker thread while the journal is written
        if self.journal is not None:
            self.journal.append(batch)
        if large:
            self.groups.wait()

    def _submit_groups(self, final: bool) -> None:
        """Hand the buffered whole row groups (all rows, if `final`) to the encoder; keep the rest."""
        table = pa.Table.from_batches(self.buffered, self.schema)
        ready = len(table) if final else len(table) - len(table) % ROW_GROUP_ROWS
        if ready:
            self.groups.submit(table.slice(0, ready))
        rest = table.slice(ready)
        self.buffered, self.rows = rest.to_batches(), len(rest)

    def abort(self) -> None:
        if not self.closed:
            self.closed = True
            if self.journal is not None:
                self.journal.close()
            self.groups.abort()

    @property
    def staged(self) -> Path:
        return self.groups.path

    def finish(self, info: FileInfo) -> FileEntry:
        self.closed = True
        try:
            if self.journal is not None:
                self.journal.close()
            self._submit_groups(final=True)
            size, digest = self.groups.finish(extra_metadata(info))
        except BaseException:
            # Stopped now: left alone, its encoder may still be writing row groups through its open
            # file (and a collected ParquetWriter writes its footer there), into whatever the `.tmp`
            # path holds by then, such as the next attempt's file.
            self.groups.abort()
            raise
        return FileEntry("parquet", size, digest)

    def close(self, info: FileInfo) -> FileEntry:
        entry = self.finish(info)
        replace_file(self.groups.path, self.final)
        if self.journal is not None:
            unlink_later(self.journal.path)
        return entry


def _open(path: Path) -> pq.ParquetFile:
    problem = files.file_problem(path)
    if problem:
        raise DatasetError(f"{path}: {problem}; rebuild it with timbrel convert {path.parent} --to parquet")
    try:
        return pq.ParquetFile(pa.memory_map(str(path)))
    except (pa.ArrowInvalid, OSError) as exc:
        raise DatasetError(
            f"{path}: not a readable Parquet file ({exc}); it may be truncated: "
            f"run timbrel verify --repair {path.parent}"
        ) from None


@register_storage("parquet")
class ParquetStorage:
    name = "parquet"
    filename = "tuples.parquet"
    journal = "tuples.parquet.journal"

    def writer(self, folder: Path, info: FileInfo, journal: bool = True) -> ParquetJournalWriter:
        return ParquetJournalWriter(folder, info, self.filename, self.journal if journal else None)

    def read(self, path: Path, task: TaskSpec) -> TupleArrays:
        pf = _open(path)
        check_schema(pf.schema_arrow, task.n_dims, path)
        try:
            return from_table(pf.read(), task.n_dims)
        except (pa.ArrowInvalid, OSError) as exc:
            raise DatasetError(
                f"{path}: corrupt data ({exc}); run timbrel verify --repair {path.parent}"
            ) from None

    def read_rows(self, path: Path, task: TaskSpec, start: int, stop: int) -> TupleArrays:
        """Only the row groups that hold rows `start:stop`, then a zero-copy slice."""
        pf = _open(path)
        check_schema(pf.schema_arrow, task.n_dims, path)
        meta = pf.metadata
        bounds = np.cumsum([0] + [meta.row_group(i).num_rows for i in range(meta.num_row_groups)])
        groups = [i for i in range(meta.num_row_groups) if bounds[i] < stop and bounds[i + 1] > start]
        if not groups:
            return empty_tuples(task.n_dims)
        table = pf.read_row_groups(groups)
        offset = int(bounds[groups[0]])
        return from_table(table.slice(start - offset, stop - start), task.n_dims)

    def meta(self, path: Path) -> FileMeta:
        """From the footer (final or finished `.tmp` file) or the stream schema (journal); reads no rows."""
        try:
            if path.name == self.journal:
                with pa.OSFile(str(path)) as source:
                    kv = pa.ipc.open_stream(source).schema.metadata or {}
            else:
                kv = pq.read_metadata(path).metadata or {}
            text = {k.decode(): v.decode() for k, v in kv.items() if k.startswith(b"timbrel.")}
        except (pa.ArrowInvalid, OSError, UnicodeDecodeError):
            return FileMeta(None, None, None)  # unreadable: reading its tuples says so
        return FileMeta.parse(
            text.get("timbrel.task"), text.get("timbrel.agent"), text.get("timbrel.manifest"), path
        )

    def recover(self, path: Path, task: TaskSpec) -> TupleArrays:
        """The whole batches of a journal, or all of a readable final or finished `.tmp` file."""
        if path.name in (self.filename, self.filename + ".tmp"):
            try:
                return self.read(path, task)
            except DatasetError:
                return empty_tuples(task.n_dims)
        batches = []
        try:
            # Read into memory, not mapped: repair rewrites this very journal, and pages of a mapped
            # file that is truncated under them raise SIGBUS when the tuples are used.
            with pa.OSFile(str(path)) as source:
                reader = pa.ipc.open_stream(source)
                if not reader.schema.equals(arrow_schema(task.n_dims)):
                    return empty_tuples(task.n_dims)
                while True:
                    batches.append(reader.read_next_batch())
        except (StopIteration, pa.ArrowInvalid, OSError):
            pass  # the journal ends, cleanly or in the middle of a batch
        table = pa.Table.from_batches(batches, arrow_schema(task.n_dims))
        return from_table(table, task.n_dims)
