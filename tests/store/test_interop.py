"""Our files need no code of ours: pyarrow, polars and DuckDB read the Parquet; mcap + Protobuf the MCAP."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from pipeline.store import open_dataset


def test_polars_reads_our_parquet(datasets: dict[str, Path]) -> None:
    import polars as pl

    ds = open_dataset(datasets["random3d"])
    t = ds.arrays()
    df = pl.read_parquet(ds.file("parquet"))
    assert df.columns == [
        "episode",
        "step",
        "state",
        "action",
        "reward",
        "next_state",
        "terminated",
        "truncated",
    ]
    assert df.schema["state"] == pl.Array(pl.Float64, 4)
    assert np.array_equal(df["state"].to_numpy(), t.state)
    assert np.array_equal(df["action"].to_numpy(), t.action)
    assert df["truncated"].sum() == 2


def test_duckdb_reads_our_parquet(datasets: dict[str, Path]) -> None:
    import duckdb

    ds = open_dataset(datasets["goal"])
    t = ds.arrays()
    path = ds.file("parquet")
    counts = duckdb.sql(
        f"select count(distinct episode), count(*), sum(terminated::int), max(state[1]) from '{path}'"
    )
    assert counts is not None
    episodes, rows, goals, x_max = counts.fetchall()[0]
    assert (episodes, rows, goals) == (3, len(t), 3)
    assert x_max == t.state[:, 0].max()
    by_action = duckdb.sql(f"select action, count(*) from '{path}' group by action")
    assert by_action is not None
    per_action = dict(by_action.fetchall())
    assert per_action == {a: int((t.action == a).sum()) for a in np.unique(t.action)}


def test_parquet_file_alone_describes_itself(datasets: dict[str, Path]) -> None:
    ds = open_dataset(datasets["random3d"])
    meta = pq.read_schema(ds.file("parquet")).metadata
    assert json.loads(meta[b"timbrel.variables"]) == ["x", "x_dot", "y", "y_dot"]
    assert json.loads(meta[b"timbrel.actions"]) == ["neutral", "west", "east", "south", "north"]
    assert json.loads(meta[b"timbrel.task"])["id"] == "mc3d"
    assert meta[b"timbrel.agent"] == b"random"


def test_plain_mcap_reader_decodes_our_messages(datasets: dict[str, Path]) -> None:
    ds = open_dataset(datasets["goal"])
    t = ds.arrays()
    with open(ds.file("mcap"), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(topics=["/transitions"]))
        episodes = [m.decoded_message for m in reader.iter_decoded_messages(topics=["/episodes"])]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert len(decoded) == len(t)
    times = np.array([m.message.log_time for m in decoded])
    assert np.all(np.diff(times) > 0)  # monotonic: a fixed step period
    for i in (0, 1, len(t) // 2, len(t) - 1):
        msg = decoded[i].decoded_message
        schema = decoded[i].schema
        assert schema is not None and schema.name == "timbrel.v1.Transition"
        assert (msg.episode, msg.step, msg.action) == (t.episode[i], t.step[i], t.action[i])
        assert list(msg.state) == list(t.state[i]) and list(msg.next_state) == list(t.next_state[i])
        assert (msg.reward, msg.terminated, msg.truncated) == (t.reward[i], t.terminated[i], t.truncated[i])
    index = ds.episodes
    assert [(e.episode, e.first_row, e.length, e.goal) for e in episodes] == list(
        zip(index.episode, index.first_row, index.length, index.goal, strict=True)
    )
    assert json.loads(metadata["timbrel.task"]["variables"]) == ["x", "x_dot"]
    assert json.loads(metadata["timbrel.manifest"]["manifest"])["counts"]["episodes"] == 3


def test_rerun_mcap_check_passes(datasets: dict[str, Path]) -> None:
    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.exists():
        pytest.skip("the rerun CLI is not installed next to this Python")
    out = subprocess.run(
        [str(rerun), "mcap", "check", str(open_dataset(datasets["random3d"]).file("mcap"))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    lines = [
        line.split() for line in out.stdout.splitlines() if "/transitions" in line or "/episodes" in line
    ]
    assert [line[0] for line in lines] == ["ok", "ok"], out.stdout


def test_mcap_written_by_the_generic_protobuf_writer_reads_back(
    tmp_path: Path, datasets: dict[str, Path]
) -> None:
    """Messages from another tool (defaults omitted, so sizes vary) go through the generic path."""
    from mcap_protobuf.writer import Writer

    from pipeline.store.formats import mcap_chunks, proto
    from pipeline.store.formats.mcap import McapStorage

    ds = open_dataset(datasets["goal"])
    t = ds.arrays()
    path = tmp_path / "other.mcap"
    cls = proto.message_class()
    with open(path, "wb") as f, Writer(f) as w:
        for i in range(len(t)):
            message = cls(
                episode=int(t.episode[i]),
                step=int(t.step[i]),
                state=list(t.state[i]),
                action=int(t.action[i]),
                reward=float(t.reward[i]),
                next_state=list(t.next_state[i]),
                terminated=bool(t.terminated[i]),
                truncated=bool(t.truncated[i]),
            )
            w.write_message("/transitions", message, log_time=i, publish_time=i)
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        assert mcap_chunks.read_transitions(stream, summary, 1, 2, None, None) is None  # not our layout
    assert McapStorage().read(path, ds.manifest.task).equals(t)


def test_mcap_fast_path_equals_the_generic_reader(
    datasets: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from pipeline.store.formats import mcap as mcap_storage

    ds = open_dataset(datasets["random3d"])
    fast = ds.arrays(format="mcap")
    with open(ds.file("mcap"), "rb") as f:
        summary = make_reader(f).get_summary()
        assert mcap_storage.read_transitions(f, summary, 1, 4, None, None) is not None  # our layout
    monkeypatch.setattr(mcap_storage, "read_transitions", lambda *args: None)
    assert open_dataset(ds.path).arrays(format="mcap").equals(fast)
    assert open_dataset(ds.path).arrays(format="mcap", episodes=[1]).equals(fast.slice(500, 1000))
