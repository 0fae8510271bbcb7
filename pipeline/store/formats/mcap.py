"""MCAP storage: `tuples.mcap`, one Protobuf message per transition, readable by generic MCAP tools.

Topic `/transitions` carries `timbrel.v1.Transition` messages with the schema
embedded (`mcap-protobuf-support`). The log time of row r is `r * STEP_NS`, so
it grows monotonically through the dataset. Each episode is one chunk, which
ends with one `timbrel.v1.Episode` message (id, first row, length, goal) on
topic `/episodes`, logged at the time of the episode's last transition. The
file starts with a `timbrel.task` metadata record (the task, its variable
and action names, the agent) and ends with a `timbrel.manifest` one.

Crash safety. The writer streams into `tuples.mcap.journal` and flushes after
every episode's chunk; `close()` writes the summary and footer and renames it
to `tuples.mcap`. A journal cut by `kill -9` has no footer, but its records
read in order up to the cut, and an episode counts as finished when its
`/episodes` message is there (a chunk torn by the cut does not decode, so the
episode in progress is dropped).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import IO, Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from pipeline.core import files
from pipeline.store.formats import proto
from pipeline.store.formats.mcap_chunks import read_transitions
from pipeline.store.formats.storage import FileInfo, FileMeta, register_storage
from pipeline.store.manifest import FileEntry, sha256
from pipeline.store.schema import DatasetError, EpisodeIndex, TupleArrays, empty_tuples
from pipeline.store.unlink import replace_file
from pipeline.tasks.spec import TaskSpec

TOPIC = "/transitions"
EPISODES_TOPIC = "/episodes"
STEP_NS = 1_000_000
"""Log-time period of one transition: 1 ms (Mountain Car has no real time; this keeps time monotonic)."""
_READ_ERRORS = (
    McapError,
    ValueError,
    KeyError,
    EOFError,
    OSError,
    AssertionError,
    IndexError,
    struct.error,
    zstandard.ZstdError,
)
"""What the mcap reader raises on a cut or damaged file (it has no single error type)."""


class McapJournalWriter:
    """Streams one chunk per episode: its transitions, then its `/episodes` message."""

    def __init__(self, folder: Path, info: FileInfo, filename: str, journal: str | None) -> None:
        self.task = task = info.task
        self.final = folder / filename
        self.journaled = journal is not None
        self.path = folder / (journal or filename + ".tmp")  # without a journal: a plain temporary file
        self.file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115  (closed by close/abort)
        # A chunk never fills up on its own: each episode's flush() ends it.
        self.writer = Writer(self.file, chunk_size=1 << 40, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="timbrel")
        self.writer.add_metadata("timbrel.task", {**task_metadata(task), "agent": info.agent})
        schema_id = register_schema(self.writer, proto.message_class())
        self.channel = self.writer.register_channel(
            TOPIC, "protobuf", schema_id, {"step_period_ns": str(STEP_NS)}
        )
        self.episode_class = proto.message_class(proto.EPISODE_NAME)
        episode_schema = register_schema(self.writer, self.episode_class)
        self.episode_channel = self.writer.register_channel(EPISODES_TOPIC, "protobuf", episode_schema)
        self.rows = 0
        self.file.flush()

    def write_episodes(self, tuples: TupleArrays, index: EpisodeIndex) -> None:
        for first, length in zip(index.first_row, index.length, strict=True):
            self.write_episode(tuples.slice(int(first), int(first + length)))

    def write_episode(self, tuples: TupleArrays) -> None:
        data = proto.encode(tuples)
        size = len(data) // len(tuples)
        add, channel, first = self.writer.add_message, self.channel, self.rows
        for i in range(len(tuples)):
            time = (first + i) * STEP_NS
            add(channel, time, data[i * size : (i + 1) * size], time, first + i)
        episode = self.episode_class(
            episode=int(tuples.episode[0]),
            first_row=first,
            length=len(tuples),
            goal=bool(tuples.terminated[-1]),
        )
        self.rows += len(tuples)
        last = (self.rows - 1) * STEP_NS
        add(self.episode_channel, last, episode.SerializeToString(), last, int(tuples.episode[0]))
        self.writer.flush()  # ends the chunk and writes it out: this episode is on disk

    def abort(self) -> None:
        if not self.file.closed:
            self.file.close()
            if not self.journaled:
                self.path.unlink(missing_ok=True)  # a plain temporary file: the source keeps the data

    @property
    def staged(self) -> Path:
        return self.path

    def finish(self, info: FileInfo) -> FileEntry:
        try:
            self.writer.add_metadata("timbrel.manifest", {k: json.dumps(v) for k, v in info.extra.items()})
            self.writer.finish()
            self.file.close()
        except BaseException:
            self.abort()  # closed now, not whenever the buffered file is collected
            raise
        return FileEntry("mcap", self.path.stat().st_size, sha256(self.path))

    def close(self, info: FileInfo) -> FileEntry:
        entry = self.finish(info)
        replace_file(self.path, self.final)
        return entry


def task_metadata(task: TaskSpec) -> dict[str, str]:
    return {
        "task": json.dumps(task.to_dict()),
        "variables": json.dumps(list(task.variable_names)),
        "actions": json.dumps(list(task.action_names)),
    }


def _check_channel(schema: Any, channel: Any, path: Path) -> None:
    if channel.message_encoding != "protobuf" or schema is None or schema.name != proto.FULL_NAME:
        raise DatasetError(
            f"{path}: topic {TOPIC} does not hold {proto.FULL_NAME} Protobuf messages; "
            f"rebuild it with timbrel convert {path.parent} --to mcap"
        )


@register_storage("mcap")
class McapStorage:
    name = "mcap"
    filename = "tuples.mcap"
    journal = "tuples.mcap.journal"

    def writer(self, folder: Path, info: FileInfo, journal: bool = True) -> McapJournalWriter:
        return McapJournalWriter(folder, info, self.filename, self.journal if journal else None)

    def read(self, path: Path, task: TaskSpec) -> TupleArrays:
        return self._read(path, task, None, None)

    def read_rows(self, path: Path, task: TaskSpec, start: int, stop: int) -> TupleArrays:
        """Only the chunks whose log times fall in the rows (the chunk index finds them)."""
        return self._read(path, task, start * STEP_NS, stop * STEP_NS)

    def _read(self, path: Path, task: TaskSpec, start: int | None, end: int | None) -> TupleArrays:
        problem = files.file_problem(path)
        if problem:
            raise DatasetError(f"{path}: {problem}; rebuild it with timbrel convert {path.parent} --to mcap")
        try:
            with open(path, "rb") as f:
                reader = make_reader(f)
                summary = reader.get_summary()
                if summary is None:
                    raise McapError("no summary section (the footer is missing)")
                channels = [c for c in summary.channels.values() if c.topic == TOPIC]
                if len(channels) != 1:
                    raise DatasetError(
                        f"{path}: no {TOPIC} topic; rebuild it with timbrel convert {path.parent} --to mcap"
                    )
                _check_channel(summary.schemas.get(channels[0].schema_id), channels[0], path)
                rows = read_transitions(f, summary, channels[0].id, task.n_dims, start, end)
                fast = None if rows is None else proto.from_rows(rows["data"], task.n_dims)
                if fast is not None:
                    return fast
                messages = reader.iter_messages(
                    topics=[TOPIC], starting_at=start, ending_before=end, log_time_order=False
                )
                data = [message.data for _, _, message in messages]
        except DatasetError:
            raise
        except _READ_ERRORS as exc:
            raise DatasetError(
                f"{path}: not a readable MCAP file ({exc!s:.120}); it may be truncated: "
                f"run timbrel verify --repair {path.parent}"
            ) from None
        return self._decode(data, task, path)

    def _decode(self, data: list[bytes], task: TaskSpec, path: Path) -> TupleArrays:
        if not data:
            return empty_tuples(task.n_dims)
        try:
            return proto.decode(data, task.n_dims)
        except Exception as exc:  # a Protobuf parse error has no stable public type
            raise DatasetError(f"{path}: a message does not decode ({exc}); re-record the dataset") from None

    def meta(self, path: Path) -> FileMeta:
        """From the file's metadata records: the summary's index of a final file, else the records in order
        up to the first chunk (a journal has only `timbrel.task`, written before any tuple)."""
        found: dict[str, dict[str, str]] = {}
        try:
            with open(path, "rb") as f:
                if path.name == self.filename:
                    found = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
                else:
                    for record in StreamReader(f, skip_magic=False).records:
                        if isinstance(record, Metadata):
                            found[record.name] = dict(record.metadata)
                        elif isinstance(record, (Chunk, Message)):
                            break
        except _READ_ERRORS:
            pass  # unreadable or cut: keep what came before; reading its tuples says what is wrong
        task = found.get("timbrel.task", {})
        manifest = found.get("timbrel.manifest", {}).get("manifest")
        return FileMeta.parse(task.get("task"), task.get("agent"), manifest, path)

    def recover(self, path: Path, task: TaskSpec) -> TupleArrays:
        """Messages of every episode whose `/episodes` message made it to disk."""
        data: list[bytes] = []
        finished, topics = 0, {}
        episode_class = proto.message_class(proto.EPISODE_NAME)
        try:
            with open(path, "rb") as f:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Channel):
                        topics[record.id] = record.topic
                    elif isinstance(record, Message) and topics.get(record.channel_id) == TOPIC:
                        data.append(record.data)
                    elif isinstance(record, Message) and topics.get(record.channel_id) == EPISODES_TOPIC:
                        episode = episode_class.FromString(record.data)
                        finished = episode.first_row + episode.length
        except _READ_ERRORS:
            pass  # the cut: keep what came before it
        return self._decode(data[:finished], task, path)
