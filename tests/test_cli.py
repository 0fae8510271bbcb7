"""Every CLI command as a subprocess."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq

import pipeline
from tests.conftest import timbrel


def test_version() -> None:
    out = timbrel("--version")
    assert out.returncode == 0
    assert out.stdout.strip() == f"timbrel {pipeline.__version__}"


def test_tasks_table_lists_every_task() -> None:
    out = timbrel("tasks")
    assert out.returncode == 0
    for spec in pipeline.tasks.SPECS.values():
        assert spec.id in out.stdout
        assert spec.gym_id in out.stdout
    assert "0.0015" in out.stdout
    assert "north" in out.stdout


def test_demo_records_transfers_compares_and_replays(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    args = ("--out", str(out), "--source-episodes", "3", "--target-episodes", "2", "--trials", "1")
    done = timbrel("demo", *args, "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "no transfer" in done.stdout and "TIMBREL" in done.stdout and "ms/step" in done.stdout
    assert (out / "source" / "manifest.json").exists()
    assert (out / "comparison.png").stat().st_size > 0
    assert (out / "timbrel.rrd").stat().st_size > 0
    transfer = pq.read_table(out / "timbrel" / "seed-0" / "episodes.parquet").to_pydict()
    plain = pq.read_table(out / "no-transfer" / "seed-0" / "episodes.parquet").to_pydict()
    assert transfer["source_rows"][0] > 0  # source instances filled in models
    assert plain["source_rows"] == [0.0, 0.0]


def test_unknown_command_fails() -> None:
    out = timbrel("frobnicate")
    assert out.returncode != 0
