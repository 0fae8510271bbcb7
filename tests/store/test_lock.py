"""One writer per dataset folder: a second writer, or a repair during a recording, is refused."""

from __future__ import annotations

import os
import signal
import time
from dataclasses import replace
from pathlib import Path

import pytest

from pipeline.bench.store import synthetic_tuples
from pipeline.store import DatasetError, DatasetWriter, RunInfo, open_dataset
from pipeline.store.manifest import read_manifest
from pipeline.store.writer import rewrite
from pipeline.tasks import get_spec
from tests.conftest import timbrel

from .test_crash import finished_episodes, start_long_recording

RUN = RunInfo(get_spec("mc2d-standard"), "random", {}, 0)


def test_a_second_writer_is_refused_until_the_first_closes(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    t = synthetic_tuples(1000, 0)
    with DatasetWriter(out, RUN) as first:
        first.write_episodes(t)
        with pytest.raises(DatasetError, match="another process is writing this dataset"):
            DatasetWriter(out, replace(RUN, seed=1), mode="append")
        with pytest.raises(DatasetError, match="another process is writing"):
            DatasetWriter(out, RUN, mode="overwrite")  # would have deleted the files being written
        with pytest.raises(DatasetError, match="rewrite its files"):
            rewrite(out, read_manifest(out), t, ("parquet",))
    with DatasetWriter(out, replace(RUN, seed=1), mode="append") as second:  # the lock went with close()
        second.write_episodes(t)
    ds = open_dataset(out)
    assert ds.manifest.episodes == 4 and ds.manifest.seeds == (0, 1)


def test_a_refused_writer_leaves_the_lock_free(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    with DatasetWriter(out, RUN) as w:
        w.write_episodes(synthetic_tuples(500, 0))
    with pytest.raises(DatasetError, match="already holds a dataset"):
        DatasetWriter(out, RUN)  # refused after it took the lock: it must give it back
    with DatasetWriter(out, RUN, mode="overwrite") as w:
        w.write_episodes(synthetic_tuples(500, 1))
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "tuples.mcap", "tuples.parquet"]


def test_cli_refuses_a_second_recording_and_a_repair_while_one_runs(tmp_path: Path) -> None:
    out = tmp_path / "busy"
    proc = start_long_recording(out)
    try:
        deadline = time.monotonic() + 120
        while min(finished_episodes(out).values(), default=0) < 2:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        for cmd in (
            ("record", "--task", "mc2d-nogoal", "--episodes", "1", "--out", out, "--overwrite"),
            ("verify", "--repair", out),
        ):
            refused = timbrel(*cmd)
            assert refused.returncode != 0
            assert refused.stderr.count("\n") == 1 and "another process is writing" in refused.stderr
            assert str(out) in refused.stderr and "Traceback" not in refused.stderr
        assert proc.poll() is None  # the recording went on
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    repaired = timbrel("verify", "--repair", out)  # the kernel dropped the dead recorder's lock
    assert repaired.returncode == 0, repaired.stderr
    assert open_dataset(out).manifest.episodes >= 2
