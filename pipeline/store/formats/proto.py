"""The Protobuf message of one transition, built in code, and a vectorized encoder/decoder for it.

Every field has a fixed width (`fixed32`, `double`, packed doubles of a known
count, bools written even when false), so every message of a dataset has the
same size and NumPy encodes a whole episode in one step. The bytes are plain
Protobuf wire format: any decoder (e.g. `mcap_protobuf.decoder.DecoderFactory`)
reads them, and messages that other tools wrote without the explicit default
fields still decode through the slow path in `decode`.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from pipeline.store.schema import DTYPES, TupleArrays

PACKAGE = "timbrel.v1"
MESSAGE = "Transition"
FULL_NAME = f"{PACKAGE}.{MESSAGE}"
EPISODE_NAME = f"{PACKAGE}.Episode"

_T = descriptor_pb2.FieldDescriptorProto
_FIELDS = (  # (name, number, type, repeated)
    ("episode", 1, _T.TYPE_FIXED32, False),
    ("step", 2, _T.TYPE_FIXED32, False),
    ("state", 3, _T.TYPE_DOUBLE, True),
    ("action", 4, _T.TYPE_FIXED32, False),
    ("reward", 5, _T.TYPE_DOUBLE, False),
    ("next_state", 6, _T.TYPE_DOUBLE, True),
    ("terminated", 7, _T.TYPE_BOOL, False),
    ("truncated", 8, _T.TYPE_BOOL, False),
)
_EPISODE_FIELDS = (  # one per finished episode, on its own topic
    ("episode", 1, _T.TYPE_UINT32),
    ("first_row", 2, _T.TYPE_UINT64),
    ("length", 3, _T.TYPE_UINT32),
    ("goal", 4, _T.TYPE_BOOL),
)


def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """`timbrel/v1/transition.proto` as a descriptor (proto3)."""
    fd = descriptor_pb2.FileDescriptorProto(
        name="timbrel/v1/transition.proto", package=PACKAGE, syntax="proto3"
    )
    msg = fd.message_type.add(name=MESSAGE)
    for name, number, kind, repeated in _FIELDS:
        label = _T.LABEL_REPEATED if repeated else _T.LABEL_OPTIONAL
        msg.field.add(name=name, number=number, type=kind, label=label, json_name=name)
    episode = fd.message_type.add(name="Episode")
    for name, number, kind in _EPISODE_FIELDS:
        episode.field.add(name=name, number=number, type=kind, label=_T.LABEL_OPTIONAL, json_name=name)
    return fd


@cache
def _pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_descriptor())
    return pool


def message_class(name: str = FULL_NAME) -> Any:
    """The generated Python class of `timbrel.v1.Transition` (or of another message of the file)."""
    return message_factory.GetMessageClass(_pool().FindMessageTypeByName(name))


def _tag(number: int, wire_type: int) -> int:
    return (number << 3) | wire_type


@cache
def wire_dtype(n_dims: int) -> np.dtype:
    """Byte layout of one message with `n_dims` state variables (tags as constant fields)."""
    if not 0 < n_dims <= 15:  # 8 * n_dims must fit a one-byte length
        raise ValueError(f"the MCAP encoding supports 1 to 15 state variables, not {n_dims}")
    scalar = {_T.TYPE_FIXED32: "<u4", _T.TYPE_DOUBLE: "<f8", _T.TYPE_BOOL: "u1"}
    parts: list[tuple[str, str]] = []
    for name, _, kind, repeated in _FIELDS:
        if repeated:
            parts += [(f"{name}_tag", "u1"), (f"{name}_len", "u1"), (name, f"({n_dims},)<f8")]
        else:
            parts += [(f"{name}_tag", "u1"), (name, scalar[kind])]
    return np.dtype([(n, np.dtype(f)) for n, f in parts])


@cache
def _header(n_dims: int) -> np.ndarray:
    """One message with only the tag and length bytes set."""
    row = np.zeros((), dtype=wire_dtype(n_dims))
    for name, number, kind, repeated in _FIELDS:
        wire = 2 if repeated else {_T.TYPE_FIXED32: 5, _T.TYPE_DOUBLE: 1}.get(kind, 0)
        row[f"{name}_tag"] = _tag(number, wire)
        if repeated:
            row[f"{name}_len"] = 8 * n_dims
    return row


def encode(t: TupleArrays) -> bytes:
    """All rows as consecutive messages of `wire_dtype(d).itemsize` bytes each."""
    rows = np.empty(len(t), dtype=wire_dtype(t.n_dims))
    rows[...] = _header(t.n_dims)
    for name, *_ in _FIELDS:
        rows[name] = getattr(t, name)
    return rows.tobytes()


def from_rows(rows: np.ndarray, n_dims: int) -> TupleArrays | None:
    """Structured rows of `wire_dtype(n_dims)` to arrays, or None if a tag or length byte is not ours."""
    header = _header(n_dims)
    tags = [n for n in rows.dtype.names or () if n.endswith(("_tag", "_len"))]
    if not all((rows[n] == header[n]).all() for n in tags):
        return None
    return TupleArrays(**{name: rows[name].astype(DTYPES[name]) for name, *_ in _FIELDS})


def decode(messages: list[bytes], n_dims: int) -> TupleArrays:
    """Messages back to arrays: vectorized when they are all ours, else through Protobuf."""
    dtype = wire_dtype(n_dims)
    if {len(m) for m in messages} == {dtype.itemsize}:
        fast = from_rows(np.frombuffer(b"".join(messages), dtype=dtype), n_dims)
        if fast is not None:
            return fast
    return _decode_slow(messages, n_dims)


def _decode_slow(messages: list[bytes], n_dims: int) -> TupleArrays:
    cls = message_class()
    parsed = [cls.FromString(m) for m in messages]
    vec = {"state", "next_state"}
    cols: dict[str, np.ndarray] = {}
    for name, *_ in _FIELDS:
        values = [list(getattr(p, name)) if name in vec else getattr(p, name) for p in parsed]
        shape = (len(parsed), n_dims) if name in vec else (len(parsed),)
        try:
            cols[name] = np.asarray(values, dtype=DTYPES[name]).reshape(shape)
        except ValueError:
            raise ValueError(f"a message's {name} does not have {n_dims} values") from None
    return TupleArrays(**cols)
