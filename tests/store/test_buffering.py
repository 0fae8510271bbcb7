"""The Parquet file is written in row groups of many episodes while the journal keeps each episode."""

from __future__ import annotations

import gc
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.commands.record import RecordConfig, record
from pipeline.store import DatasetWriter, RunInfo, open_dataset
from pipeline.store.formats import parquet as parquet_storage
from pipeline.store.formats import row_groups as row_groups
from pipeline.store.manifest import sha256
from pipeline.tasks import get_spec
from tests.conftest import timbrel

from .test_crash import finished_episodes
from .test_roundtrip import _tuples

RUN = RunInfo(get_spec("mc2d-standard"), "random", {}, 0)


def test_episodes_are_buffered_into_whole_row_groups(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(parquet_storage, "ROW_GROUP_ROWS", 50)
    t = _tuples(7, 30, 2, seed=0)
    with DatasetWriter(tmp_path / "ds", RUN, formats=("parquet",)) as w:
        for e in range(7):
            w.write_episode(t.slice(30 * e, 30 * (e + 1)))
            assert finished_episodes(tmp_path / "ds") == {"parquet": e + 1}  # the journal has each one
    ds = open_dataset(tmp_path / "ds")
    meta = pq.ParquetFile(ds.file("parquet")).metadata
    assert [meta.row_group(i).num_rows for i in range(meta.num_row_groups)] == [50, 50, 50, 50, 10]
    assert ds.arrays().equals(t)
    assert ds.manifest.files["tuples.parquet"].sha256 == sha256(ds.file("parquet"))  # hashed while written
    summary = json.loads(meta.metadata[b"timbrel.manifest"])  # added at close, after the row groups
    assert summary["counts"] == {"episodes": 7, "transitions": 210, "goals": 7}
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == ["manifest.json", "tuples.parquet"]


def test_a_bulk_call_is_encoded_whole_with_what_was_buffered(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As `--append` writes: the old episodes in one call, then new ones; nothing is left to close."""
    monkeypatch.setattr(parquet_storage, "ROW_GROUP_ROWS", 50)
    t = _tuples(7, 30, 2, seed=2)
    with DatasetWriter(tmp_path / "ds", RUN, formats=("parquet",)) as w:
        w.write_episode(t.slice(0, 30))  # buffered
        w.write_episodes(t.slice(30, 150))  # 4 episodes: with the buffered one, 150 rows in 3 groups
        writer = w.writers[0]
        assert isinstance(writer, parquet_storage.ParquetJournalWriter)
        assert writer.rows == 0  # all encoded before the call returned
        w.write_episodes(t.slice(150, 210))  # 2 episodes, 60 rows: larger than a group
    meta = pq.ParquetFile(open_dataset(tmp_path / "ds").file("parquet")).metadata
    assert [meta.row_group(i).num_rows for i in range(meta.num_row_groups)] == [50, 50, 50, 50, 10]
    assert open_dataset(tmp_path / "ds").arrays().equals(t)


@pytest.mark.parametrize("rows", [1000, 50], ids=["buffered", "encoded-whole"])
def test_the_caller_may_reuse_its_arrays_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, rows: int
) -> None:
    monkeypatch.setattr(parquet_storage, "ROW_GROUP_ROWS", rows)
    t = _tuples(3, 40, 2, seed=1)  # 120 rows: below 1000, above 2 x 50
    expected = t.copy()
    with DatasetWriter(tmp_path / "ds", RUN, formats=("parquet",)) as w:
        w.write_episodes(t)
        for column in t.columns().values():  # the caller's buffer, reused
            column[...] = column[::-1].copy()
    assert open_dataset(tmp_path / "ds").arrays().equals(expected)


def test_an_error_mid_recording_keeps_the_journal_and_drops_the_unfinished_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(parquet_storage, "ROW_GROUP_ROWS", 50)
    t = _tuples(5, 30, 2, seed=2)
    with pytest.raises(RuntimeError), DatasetWriter(tmp_path / "ds", RUN, formats=("parquet",)) as w:
        w.write_episodes(t)  # 150 rows: three row groups already encoded
        raise RuntimeError("the agent crashed")
    names = sorted(p.name for p in (tmp_path / "ds").iterdir())
    assert names == ["manifest.json", "tuples.parquet.journal"]
    assert timbrel("verify", "--repair", tmp_path / "ds").returncode == 0
    assert open_dataset(tmp_path / "ds").arrays().equals(t)


CHILD = """
import sys
from pathlib import Path
from pipeline.store.formats import parquet as parquet_storage
from pipeline.commands.record import RecordConfig, record
parquet_storage.ROW_GROUP_ROWS = 700  # a row group every 1.4 episodes, so some are on disk at the kill
record(RecordConfig(out=Path(sys.argv[1]), task="mc2d-nogoal", episodes=100000, seed=3,
                    formats=("parquet",), progress=False))
"""


def test_kill_9_after_row_groups_were_written_loses_only_the_episode_in_progress(tmp_path: Path) -> None:
    out = tmp_path / "crashed"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(out)], stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while finished_episodes(out).get("parquet", 0) < 4:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "no 4 finished episodes after 120 s"
            time.sleep(0.02)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    unfinished = out / "tuples.parquet.tmp"
    assert unfinished.stat().st_size > 1000  # row groups were encoded before the kill
    with pytest.raises(Exception):  # noqa: B017  (no footer: pyarrow cannot open it)
        pq.ParquetFile(unfinished)
    n = finished_episodes(out)["parquet"]
    assert timbrel("verify", "--repair", out).returncode == 0
    ds = open_dataset(out)
    assert ds.manifest.episodes == n and sorted(p.name for p in out.iterdir()) == [
        "manifest.json",
        "tuples.parquet",
    ]
    ref = record(
        RecordConfig(
            out=tmp_path / "ref", task="mc2d-nogoal", episodes=n, seed=3, formats=("parquet",), progress=False
        )
    )
    assert ref.transitions == ds.manifest.transitions
    assert ds.arrays().equals(open_dataset(tmp_path / "ref").arrays())


def test_a_repair_that_dies_keeps_the_journal_it_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pipeline.store.repair import repair

    t = _tuples(4, 30, 2, seed=4)
    w = DatasetWriter(tmp_path / "ds", RUN, formats=("parquet",))
    for e in range(4):
        w.write_episode(t.slice(30 * e, 30 * (e + 1)))
    w.close(complete=False)  # as after a crash: the journal holds the 4 episodes
    journal = tmp_path / "ds" / "tuples.parquet.journal"
    before = journal.read_bytes()

    def die(self: object, metadata: dict[str, str]) -> tuple[int, str]:
        raise OSError("disk full")

    encode = row_groups.RowGroupWriter._encode

    def slow(self: row_groups.RowGroupWriter, table: pa.Table) -> None:
        time.sleep(0.2)  # as on a loaded machine: still encoding when the failed finish returns
        encode(self, table)

    with monkeypatch.context() as m:
        m.setattr(row_groups.RowGroupWriter, "finish", die)
        m.setattr(row_groups.RowGroupWriter, "_encode", slow)
        with pytest.raises(OSError, match="disk full"):
            repair(tmp_path / "ds")
    assert journal.read_bytes() == before  # the rewrite wrote elsewhere
    # The failed rewrite's writer is stopped and its file gone: left running, its encoder went on
    # writing through its open file into the next attempt's file at the same path (the final file then
    # failed its checksum, in 1 of several runs of the suite on a loaded machine).
    assert not (tmp_path / "ds" / "tuples.parquet.tmp").exists()
    repair(tmp_path / "ds")
    gc.collect()
    assert open_dataset(tmp_path / "ds", rehash=True).arrays().equals(t)  # rehash: checks the checksum
    assert not journal.exists()


def test_the_growing_hash_equals_the_whole_files_across_appends(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Appends of odd sizes, each hashed from an unaligned offset, in reads shorter and longer than them."""
    monkeypatch.setattr(row_groups, "CHUNK", 4096)
    path = tmp_path / "growing.bin"
    data = os.urandom(3 * 4096 + 1234)
    with open(path, "wb", buffering=0) as f:
        growing = row_groups.GrowingFileHash(path)
        for cut in (1, 4095, 4097, 9000, len(data)):
            f.write(data[f.tell() : cut])
            growing.upto(cut)
        got = growing.hexdigest(len(data))
    assert got == hashlib.sha256(data).hexdigest()
    assert got == sha256(path)
