"""Parquet storage: one `tuples.parquet` any Parquet reader (pyarrow, DuckDB, polars) opens.

Columns: `episode` int32, `step` int32, `state` fixed_size_list<double>[d],
`action` int8, `reward` double, `next_state` fixed_size_list<double>[d],
`terminated` bool, `truncated` bool; the task, its variable and action names
go into the key-value metadata.

Crash safety. A Parquet footer is only written when the file is closed, so a
Parquet file cut by `kill -9` is unreadable. While recording, the writer
therefore streams each finished episode as one record batch into an Arrow IPC
stream, `tuples.parquet.journal`, and flushes it to the OS; a killed stream is
readable up to its last whole batch. `close()` writes `tuples.parquet` from the
journal in one pass (atomically, via a temporary name) and deletes the
journal; `timbrel verify --repair` does the same for the journal a crash left.
Each `write_episodes` call (one episode when recording) is one batch, so a
batch is either whole on disk or dropped by the recovery.
"""

from __future__ import annotations

import json
import os
from functools import cache
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.store.schema import COLUMNS, DatasetError, EpisodeIndex, TupleArrays, empty_tuples
from pipeline.store.storage import FileInfo, register_storage
from pipeline.tasks.spec import TaskSpec

ROW_GROUP_ROWS = 1 << 20
"""Rows per row group: one group up to a million tuples, so a full read is zero-copy."""
_DICTIONARY = ["episode", "step", "action", "reward"]
"""Columns worth dictionary encoding (states are nearly all distinct)."""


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
        **{f"timbrel.{k}": json.dumps(v) for k, v in info.extra.items()},
    }


class ParquetJournalWriter:
    """Streams episodes into the Arrow IPC journal; `close` writes the Parquet file."""

    def __init__(self, folder: Path, task: TaskSpec, filename: str, journal: str) -> None:
        self.task = task
        self.final = folder / filename
        self.path = folder / journal
        # Buffered, so that a batch reaches the OS in one write at its flush, not one per buffer.
        self.sink = pa.BufferedOutputStream(pa.OSFile(str(self.path), "wb"), buffer_size=1 << 20)
        self.schema = arrow_schema(task.n_dims)
        self.stream = pa.ipc.new_stream(self.sink, self.schema)

    def write_episodes(self, tuples: TupleArrays, index: EpisodeIndex) -> None:
        self.stream.write_batch(to_batch(tuples))  # one batch: whole on disk or dropped by the recovery
        self.sink.flush()

    def abort(self) -> None:
        if not self.sink.closed:
            self.stream.close()
            self.sink.close()

    def close(self, info: FileInfo) -> Path:
        self.abort()
        with pa.memory_map(str(self.path)) as source:
            table = pa.ipc.open_stream(source).read_all()
        write_parquet(table, info, self.final)
        self.path.unlink()
        return self.final


def write_parquet(table: pa.Table, info: FileInfo, path: Path) -> None:
    """Write atomically: a temporary file renamed over `path`."""
    table = table.replace_schema_metadata(file_metadata(info))
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp, row_group_size=ROW_GROUP_ROWS, use_dictionary=_DICTIONARY)
    os.replace(tmp, path)


def _open(path: Path) -> pq.ParquetFile:
    if not path.is_file():
        raise DatasetError(f"{path}: missing; rebuild it with timbrel convert {path.parent} --to parquet")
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

    def writer(self, folder: Path, task: TaskSpec) -> ParquetJournalWriter:
        return ParquetJournalWriter(folder, task, self.filename, self.journal)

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

    def recover(self, path: Path, task: TaskSpec) -> TupleArrays:
        """The whole batches of a journal, or all of a readable final file."""
        if path.name == self.filename:
            try:
                return self.read(path, task)
            except DatasetError:
                return empty_tuples(task.n_dims)
        batches = []
        try:
            with pa.memory_map(str(path)) as source:
                reader = pa.ipc.open_stream(source)
                if not reader.schema.equals(arrow_schema(task.n_dims)):
                    return empty_tuples(task.n_dims)
                while True:
                    batches.append(reader.read_next_batch())
        except (StopIteration, pa.ArrowInvalid, OSError):
            pass  # the journal ends, cleanly or in the middle of a batch
        table = pa.Table.from_batches(batches, arrow_schema(task.n_dims))
        return from_table(table, task.n_dims)
