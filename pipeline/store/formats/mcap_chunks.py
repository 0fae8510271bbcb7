"""A vectorized reader for the chunks our MCAP writer makes (the generic reader is the fallback).

The `mcap` library parses every record in Python (about 10 µs per message).
Our chunks hold one episode: maybe the schema and channel records, then a run
of Message records of one fixed size on `/transitions`, then the episode's
`/episodes` message. Such a run is one NumPy structured array. Layouts per the
MCAP spec: a record is `opcode u8 | length u64 | content`; a Chunk's content is
`start u64 | end u64 | uncompressed size u64 | crc u32 | compression str |
records (u64 length + bytes)`; a Message's is `channel u16 | sequence u32 |
log time u64 | publish time u64 | data`. Anything else returns None and the
caller uses the library. Integrity is the file's SHA-256, checked by the
dataset reader, so chunk CRCs are not recomputed here.
"""

from __future__ import annotations

import struct
from typing import IO, Any

import numpy as np
import zstandard

from pipeline.store.formats import proto

_CHUNK, _MESSAGE = 0x06, 0x05
_RECORD_HEADER = 9  # opcode + length


def record_dtype(n_dims: int) -> np.dtype:
    """One whole Message record holding one transition."""
    return np.dtype(
        [
            ("opcode", "u1"),
            ("length", "<u8"),
            ("channel", "<u2"),
            ("sequence", "<u4"),
            ("log_time", "<u8"),
            ("publish_time", "<u8"),
            ("data", proto.wire_dtype(n_dims)),
        ]
    )


def _chunk_records(raw: bytes) -> bytes | None:
    """The uncompressed records of one Chunk record, or None if it is not one we can read."""
    if len(raw) < _RECORD_HEADER + 32 or raw[0] != _CHUNK:
        return None
    uncompressed_size = struct.unpack_from("<Q", raw, _RECORD_HEADER + 16)[0]
    (name_length,) = struct.unpack_from("<I", raw, _RECORD_HEADER + 28)
    at = _RECORD_HEADER + 32
    compression = raw[at : at + name_length]
    at += name_length
    (data_length,) = struct.unpack_from("<Q", raw, at)
    data = raw[at + 8 : at + 8 + data_length]
    if compression == b"zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=uncompressed_size)
    return data if compression == b"" else None


def _walk(records: bytes, start: int, channel: int) -> int | None:
    """Offset of the first Message of `channel` from `start` on; len(records) if none; None if malformed."""
    at = start
    while at < len(records):
        if at + _RECORD_HEADER > len(records):
            return None
        (length,) = struct.unpack_from("<Q", records, at + 1)
        if records[at] == _MESSAGE and struct.unpack_from("<H", records, at + _RECORD_HEADER)[0] == channel:
            return at
        at += _RECORD_HEADER + length
    return at if at == len(records) else None


def _transitions(records: bytes, channel: int, dtype: np.dtype) -> np.ndarray | None:
    """The chunk's run of transition records as a structured array (None: not our layout)."""
    first = _walk(records, 0, channel)
    if first is None or first == len(records):
        return None if first is None else np.zeros(0, dtype)
    rows = np.frombuffer(records, dtype, count=(len(records) - first) // dtype.itemsize, offset=first)
    ok = (rows["opcode"] == _MESSAGE) & (rows["length"] == dtype.itemsize - _RECORD_HEADER)
    ok &= rows["channel"] == channel
    n = len(rows) if ok.all() else int(np.argmin(ok))
    after = first + n * dtype.itemsize
    if _walk(records, after, channel) != len(records):  # another transition later on: not our layout
        return None
    return rows[:n]


def read_transitions(
    f: IO[bytes], summary: Any, channel: int, n_dims: int, start: int | None, end: int | None
) -> np.ndarray | None:
    """Transition records of every chunk overlapping log times [start, end), in file order."""
    dtype = record_dtype(n_dims)
    parts = []
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if (start is not None and index.message_end_time < start) or (
            end is not None and index.message_start_time >= end
        ):
            continue
        f.seek(index.chunk_start_offset)
        records = _chunk_records(f.read(index.chunk_length))
        rows = None if records is None else _transitions(records, channel, dtype)
        if rows is None:
            return None
        parts.append(rows)
    rows = np.concatenate(parts) if parts else np.zeros(0, dtype)
    if start is not None or end is not None:
        times = rows["log_time"]
        keep = (times >= (start or 0)) & (times < (end if end is not None else np.iinfo(np.uint64).max))
        rows = rows[keep]
    return rows
