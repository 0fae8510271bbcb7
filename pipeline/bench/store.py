"""`timbrel bench store`: write and read throughput of our Parquet and MCAP paths vs the raw libraries.

What each row times, on the same 1,000,000 synthetic tuples (2,000 episodes of 500 steps):

- `parquet write, 1 bulk call`: `DatasetWriter` taking every tuple in one
  `write_episodes` call (as `--append` does with the old episodes), with all
  it does: episode checks, the crash journal, the Parquet file, its SHA-256,
  the manifest.
- `parquet write, convert/repair`: `writer.rewrite`, the path of `timbrel
  convert` and `verify --repair`: the same but without a journal, since the
  copy it rewrites from stays on disk until the new file is whole.
  Baseline of both: `pyarrow.parquet.write_table` of the same table with the
  same options as ours (`parquet_storage.WRITE_OPTIONS`: snappy, dictionary
  for the four small-valued columns only, statistics on) and the same row
  group size.
- `parquet write, 1 call/episode`: the same through 2,000 `write_episode` calls,
  as when recording, against that same one-call baseline, and against pyarrow's
  own streaming `ParquetWriter` writing one row group per episode (no crash
  safety; the same options). The 0.8 goal is for the one-call rows,
  the like-for-like comparison with one `write_table` of the same arrays:
  recording pays its per-episode checks and journal flush (100-200 us an
  episode) 2,000 times here, but a recording agent spends milliseconds on
  each of an episode's hundreds of steps, so this row only says how little
  the store adds to it.
- `parquet read, first open`: `open_dataset(...).arrays()` on a file this
  process has not checked yet: size check, SHA-256 of the whole file (on a
  second thread, while the file decodes), schema check, NumPy arrays,
  finiteness check. Baseline: `pyarrow.parquet.read_table` of the raw file.
- `parquet read, checksum remembered`: the same read once this process has
  checked the file and its stamp (size, mtime, ctime, inode) is unchanged, so
  no SHA-256 (see `pipeline/store/checksums.py`); everything else as above.
  The file must be 2 s old for its check to be remembered, so the bench waits
  for that if the earlier rows took less.
- `mcap write` / `mcap read`: `DatasetWriter` episode by episode into MCAP, and
  a first-open read (SHA-256 + our vectorized decoder), against an `mcap`
  `Writer.add_message` loop of pre-encoded messages and an `iter_messages` loop
  that decodes nothing.

Each figure is the best of `ROUNDS` runs in one process. The runs are
interleaved: each round times every write once (ours and the baselines, one
after the other), then each read, so a burst of load from elsewhere on the
machine (a neighbouring VM, an experiment) slows both sides of a ratio alike
instead of only the row that happened to run during it. Ours uses up to three
threads while writing Parquet (the caller, the encoder, the hasher) and
pyarrow's read threads; the baselines use what pyarrow uses by default (one
thread to write, its thread pool to read).

    timbrel bench store          # one to two minutes
    timbrel bench store --quick  # 5,000 tuples: a smoke test, ratios not meaningful
"""

from __future__ import annotations

import itertools
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap.writer import Writer

from pipeline.bench.table import BenchConfig, BenchRow, register_bench
from pipeline.store import DatasetWriter, RunInfo, TupleArrays, checksums, open_dataset
from pipeline.store.checksums import FileStamp
from pipeline.store.formats import proto
from pipeline.store.formats.mcap import STEP_NS, TOPIC
from pipeline.store.formats.parquet import ROW_GROUP_ROWS, WRITE_OPTIONS, to_table
from pipeline.store.manifest import read_manifest
from pipeline.store.writer import rewrite
from pipeline.tasks import get_spec

EPISODE_STEPS = 500
"""Steps per synthetic episode (Mountain Car's step limit)."""


def synthetic_tuples(n: int, seed: int) -> TupleArrays:
    """`n` valid tuples of `mc2d-standard`: 500-step episodes, next_state chained to state, x short of
    the goal (so that no state ends an episode early)."""
    rng = np.random.default_rng(seed)
    episodes = -(-n // EPISODE_STEPS)
    step = np.arange(n, dtype=np.int32) % EPISODE_STEPS
    episode = (np.arange(n) // EPISODE_STEPS).astype(np.int32)
    states = rng.uniform([-1.2, -0.07], [0.5, 0.07], size=(n + episodes, 2))
    rows = np.arange(n) + episode  # each episode owns len+1 consecutive states
    last = np.zeros(n, dtype=bool)
    last[np.minimum(np.arange(1, episodes + 1) * EPISODE_STEPS, n) - 1] = True
    return TupleArrays(
        episode=episode,
        step=step,
        state=states[rows],
        action=rng.integers(0, 3, n).astype(np.int8),
        reward=np.full(n, -1.0),
        next_state=states[rows + 1],
        terminated=np.zeros(n, dtype=bool),
        truncated=last,
    )


ROUNDS = 5
"""Interleaved rounds per measurement; each figure is the best round."""


def _interleaved(fns: dict[str, Callable[[], object]], rounds: int) -> dict[str, float]:
    """Best wall time of each function over `rounds` rounds, each round running every function once."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(rounds):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def _write_ours(t: TupleArrays, folder: Path, fmt: str, per_episode: bool) -> None:
    """Through `DatasetWriter`: one `write_episode` per episode (as when recording) or one bulk call."""
    run = RunInfo(get_spec("mc2d-standard"), "random", {}, 0)
    with DatasetWriter(folder, run, formats=(fmt,), mode="overwrite") as w:
        if not per_episode:
            w.write_episodes(t)
            return
        bounds = np.flatnonzero(np.diff(t.episode, prepend=-1, append=-1))
        for a, b in itertools.pairwise(bounds):
            w.write_episode(t.slice(int(a), int(b)))


def _rewrite(t: TupleArrays, folder: Path) -> None:
    """What `timbrel convert` does once it has read the source format: `rewrite` to Parquet."""
    rewrite(folder, read_manifest(folder), t, ("parquet",))


def _write_raw_mcap(t: TupleArrays, path: Path) -> Callable[[], None]:
    data = proto.encode(t)
    size = len(data) // len(t)
    messages = [data[i * size : (i + 1) * size] for i in range(len(t))]  # pre-encoded, outside the timing

    def write() -> None:
        with open(path, "wb") as f:
            w = Writer(f)
            w.start()
            schema = w.register_schema(
                proto.FULL_NAME, "protobuf", proto.file_descriptor().SerializeToString()
            )
            channel = w.register_channel(TOPIC, "protobuf", schema)
            for i, m in enumerate(messages):
                w.add_message(channel, i * STEP_NS, m, i * STEP_NS, i)
            w.finish()

    return write


def _write_raw_parquet(table: pa.Table, path: Path) -> None:
    pq.write_table(table, path, row_group_size=ROW_GROUP_ROWS, **WRITE_OPTIONS)


def _write_raw_parquet_per_episode(table: pa.Table, path: Path) -> None:
    """pyarrow's own streaming writer, one row group per 500-step episode (no crash safety)."""
    with pq.ParquetWriter(path, table.schema, **WRITE_OPTIONS) as w:
        for start in range(0, len(table), EPISODE_STEPS):
            w.write_table(table.slice(start, EPISODE_STEPS))


def _read_raw_mcap(path: Path) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def _row(what: str, n: int, ours: float, raw: float, baseline: str, note: str = "") -> BenchRow:
    return BenchRow("store", what, n / ours, n / raw, "tuples/s", baseline, note=note)


def _read_fresh(folder: Path, fmt: str) -> None:
    checksums.forget()  # nothing checked yet: this read hashes the file
    open_dataset(folder).arrays(format=fmt)


def _remembered(folder: Path) -> Callable[[], object]:
    """A read of `folder`'s Parquet file whose checksum this process has already checked."""
    path = folder / "tuples.parquet"
    age = time.time_ns() - FileStamp.of(path).ctime_ns
    time.sleep(max(0, checksums.RACY_NS - age) / 1e9 + 0.01)
    ds = open_dataset(folder)
    ds.arrays()
    if not checksums.is_remembered(path, ds.manifest.files[path.name].sha256):
        raise RuntimeError(f"{path}: its checksum was not remembered; the bench would time a rehash")
    return lambda: open_dataset(folder).arrays()


def _parquet_write_rows(n: int, best: dict[str, float]) -> list[BenchRow]:
    write_table = "pq.write_table, same options"
    raw, streamed = best["raw parquet"], best["ours, 1 call/episode"]
    return [
        _row("parquet write, 1 bulk call", n, best["ours, bulk"], raw, write_table, "goal >= 0.8"),
        _row("parquet write, convert/repair", n, best["ours, rewrite"], raw, write_table, "goal >= 0.8"),
        _row("parquet write, 1 call/episode", n, streamed, raw, write_table, "recording; see the docstring"),
        _row(
            "parquet write, 1 call/episode",
            n,
            streamed,
            best["raw parquet, 1 row group/episode"],
            "pq.ParquetWriter, 1 row group/episode",
        ),
    ]


@register_bench("store")
def bench_store(cfg: BenchConfig) -> list[BenchRow]:
    n = 5_000 if cfg.quick else 1_000_000
    t = synthetic_tuples(n, cfg.seed)
    with tempfile.TemporaryDirectory(prefix="timbrel-bench-") as tmp:
        root = Path(tmp)
        table, rounds = to_table(t), 1 if cfg.quick else ROUNDS
        writes = _interleaved(
            {
                "raw parquet": lambda: _write_raw_parquet(table, root / "raw.parquet"),
                "raw parquet, 1 row group/episode": lambda: _write_raw_parquet_per_episode(
                    table, root / "stream.parquet"
                ),
                "ours, 1 call/episode": lambda: _write_ours(t, root / "pq", "parquet", True),
                "ours, rewrite": lambda: _rewrite(t, root / "pq"),
                "ours, bulk": lambda: _write_ours(t, root / "pq", "parquet", False),
                "raw mcap": _write_raw_mcap(t, root / "raw.mcap"),
                "ours, mcap": lambda: _write_ours(t, root / "mc", "mcap", True),
            },
            rounds,
        )
        remembered = _remembered(root / "pq")
        reads = _interleaved(
            {
                "raw parquet": lambda: pq.read_table(root / "raw.parquet"),
                "ours, first open": lambda: _read_fresh(root / "pq", "parquet"),
                "ours, remembered": remembered,
                "ours, mcap": lambda: _read_fresh(root / "mc", "mcap"),
                "raw mcap": lambda: _read_raw_mcap(root / "raw.mcap"),
            },
            rounds,
        )
    return [*_parquet_write_rows(n, writes), *_other_rows(n, writes, reads)]


def _other_rows(n: int, writes: dict[str, float], reads: dict[str, float]) -> list[BenchRow]:
    """The Parquet read rows and the MCAP rows."""
    raw_read, read_table = reads["raw parquet"], "pq.read_table"
    return [
        _row("parquet read, first open (+sha256)", n, reads["ours, first open"], raw_read, read_table),
        _row("parquet read, checksum remembered", n, reads["ours, remembered"], raw_read, read_table,
             "goal >= 0.8"),
        _row("mcap write, 1 call/episode", n, writes["ours, mcap"], writes["raw mcap"],
             "mcap add_message loop, pre-encoded", "goal >= 0.7"),
        _row("mcap read, first open (+sha256)", n, reads["ours, mcap"], reads["raw mcap"],
             "mcap iter_messages loop, no decoding"),
    ]  # fmt: skip
