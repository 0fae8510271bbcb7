"""`timbrel learn` end to end as a subprocess, and the agent benchmark at its tiniest."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline import cli
from pipeline.bench.agent import AgentCase, _act_query_row, _run
from pipeline.bench.table import BenchConfig
from pipeline.commands.record import RecordConfig, record
from tests.conftest import timbrel


def test_learn_writes_the_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = timbrel("learn", "--task", "mc2d-standard", "--episodes", "3", "--seed", "1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "3 episodes" in done.stdout
    table = pq.read_table(out / "episodes.parquet").to_pylist()
    assert [row["episode"] for row in table] == [0, 1, 2]
    assert all(0 < row["steps"] <= 500 and row["return"] == -row["steps"] for row in table)
    assert {"success", "seconds", "known_fraction", "backups", "source_rows", "source_instances"} <= set(
        table[0]
    )
    assert table[-1]["known_fraction"] > 0
    config = json.loads((out / "config.json").read_text())
    assert config["agent"]["preset"] == "mc2d" and config["learn"]["seed"] == 1
    assert json.loads((out / "task.json").read_text())["id"] == "mc2d-standard"
    assert (out / "curve.png").stat().st_size > 1000


def test_learn_takes_a_preset_and_overrides(tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = timbrel(
        "learn", "--task", "mc2d-standard", "--episodes", "1", "--out", str(out), "--preset", "original",
        "--set", "threshold=2", "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    agent = json.loads((out / "config.json").read_text())["agent"]
    assert agent["preset"] == "original" and agent["threshold"] == 2.0 and agent["breadth"] == 1 / 16


def test_learn_bad_input_is_one_line(tmp_path: Path) -> None:
    for args, message in [
        (("--task", "mc4d"), "unknown task 'mc4d'"),
        (("--set", "breadth=-1"), "breadth b must be a positive number"),
        (("--set", "breadth"), "--set expects NAME=VALUE"),
        (("--preset", "fast"), "unknown Fitted R-MAX preset 'fast'"),
    ]:
        done = timbrel(
            "learn", "--episodes", "1", "--out", str(tmp_path / "x"), "--task", "mc2d-standard", *args
        )
        assert done.returncode == 2
        assert message in done.stderr and "Traceback" not in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1


def test_agent_benchmark_runs() -> None:
    rows = _run(AgentCase("mc2d-standard", "mc2d", 1, 1, 2), BenchConfig(quick=True))
    assert [r.unit for r in rows] == ["ms/step", "ms/step", "backups/step", "MiB"]
    assert all(r.ours > 0 and r.baseline > 0 for r in rows)


def test_act_query_benchmark_times_the_bucket_index_against_brute_force() -> None:
    row = _act_query_row(BenchConfig(quick=True))
    assert row.unit == "us/query" and row.baseline_name == "brute-force nearest first"
    assert row.ours > 0 and row.baseline > 0 and "2000 instances" in row.what


def test_learn_trials_prints_the_papers_figures(tmp_path: Path) -> None:
    out = tmp_path / "many"
    done = timbrel(
        "learn", "--task", "mc2d-standard", "--episodes", "2", "--trials", "2", "--out", str(out),
        "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 2 and len(summary["first goal episode per trial (0: never)"]) == 2
    assert (out / "seed-1" / "episodes.parquet").exists()
    assert "mean steps, last 20 episodes" in done.stdout


def test_learn_records_every_instance_as_a_dataset(tmp_path: Path) -> None:
    out, ds = tmp_path / "run", tmp_path / "ds"
    done = timbrel(
        "learn", "--task", "mc2d-standard", "--episodes", "2", "--out", str(out), "--record", str(ds),
        "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    steps = sum(pq.read_table(out / "episodes.parquet").column("steps").to_pylist())
    info = timbrel("inspect", str(ds))
    assert info.returncode == 0, info.stderr
    assert f"transitions  {steps}" in info.stdout and "fitted-rmax" in info.stdout


def test_learn_with_a_source_uses_translated_instances(tmp_path: Path) -> None:
    source = tmp_path / "source"
    done = timbrel(
        "record", "--task", "mc2d-standard", "--agent", "fitted-rmax", "--episodes", "2", "--out", str(source)
    )
    assert done.returncode == 0, done.stderr
    out = tmp_path / "run"
    coarse = ("--set", "grid_points=4")  # a fast target grid
    done = timbrel(
        "learn", "--task", "mc3d", "--episodes", "1", "--source", str(source), "--out", str(out), *coarse
    )
    assert done.returncode == 0, done.stderr
    row = pq.read_table(out / "episodes.parquet").to_pylist()[0]
    assert row["source_rows"] > 0 and row["source_instances"] >= row["source_rows"]
    learned = json.loads((out / "config.json").read_text())["learn"]
    assert learned["source"] == str(source) and learned["merge"] == "pairs"
    # The other merge ranks the same candidates differently: other models, other statistics.
    other = tmp_path / "nearest"
    done = timbrel(
        "learn", "--task", "mc3d", "--episodes", "1", "--source", str(source), "--merge", "nearest",
        "--out", str(other), *coarse,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads((other / "config.json").read_text())["learn"]["merge"] == "nearest"
    other_row = pq.read_table(other / "episodes.parquet").to_pylist()[0]
    model = ("steps", "backups", "source_rows", "source_instances")
    assert [other_row[c] for c in model] != [row[c] for c in model], (row, other_row)
    # A source whose task has no mapping to the target, and a mapping without a source: one-line errors.
    for args, message in [
        (("--task", "mc2d-highpower", "--source", str(source)), "mapping"),
        (("--task", "mc3d", "--mapping", str(tmp_path / "m.toml")), "needs a source dataset"),
        (("--task", "mc3d", "--source", str(tmp_path / "nowhere")), "nowhere"),
    ]:
        bad = timbrel("learn", "--episodes", "1", "--out", str(tmp_path / "bad"), *args)
        assert bad.returncode == 2, bad.stdout
        assert message in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_learn_says_when_the_guard_switched_transfer_off(tmp_path: Path) -> None:
    source = tmp_path / "nogoal"
    done = timbrel(
        "record", "--task", "mc2d-nogoal", "--agent", "fitted-rmax", "--episodes", "2", "--out", str(source)
    )
    assert done.returncode == 0, done.stderr
    small = ("--task", "mc3d", "--episodes", "1", "--set", "grid_points=3")
    guarded, paper = tmp_path / "guarded", tmp_path / "paper"
    done = timbrel("learn", *small, "--source", str(source), "--out", str(guarded), "--quiet")
    assert done.returncode == 0, done.stderr
    notes = [line for line in done.stderr.splitlines() if "transfer guard" in line]
    assert len(notes) == 1 and "switched the source off in episode 1, step 0" in notes[0], done.stderr
    row = pq.read_table(guarded / "episodes.parquet").to_pylist()[0]
    assert row["guard_source_off"] == 1.0 and row["source_rows"] == 0
    assert json.loads((guarded / "config.json").read_text())["agent"]["transfer_guard"] == "on"
    # The paper's TIMBREL, one switch away: recorded, silent, no guard columns.
    off = ("--set", "transfer_guard=none")
    done = timbrel("learn", *small, *off, "--source", str(source), "--out", str(paper), "--quiet")
    assert done.returncode == 0 and "transfer guard" not in done.stderr, done.stderr
    row = pq.read_table(paper / "episodes.parquet").to_pylist()[0]
    assert row["source_rows"] > 0 and not any(k.startswith("guard") for k in row)
    assert json.loads((paper / "config.json").read_text())["agent"]["transfer_guard"] == "none"


# --- a refused learn creates nothing (issue 32) ------------------------------------------------------
LEARN = ("learn", "--task", "mc2d-standard", "--episodes", "1", "--agent", "random", "--quiet")


def refused(capsys: pytest.CaptureFixture[str], *args: str | Path) -> str:
    """Run `timbrel ARGS` in-process: exit 2 with one line on stderr."""
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "Traceback" not in err, err
    return err


def test_a_learn_whose_record_dataset_is_refused_writes_no_run_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = tmp_path / "ds"
    record(RecordConfig(out=ds, task="mc2d-standard", agent="random", episodes=1, progress=False))
    err = refused(capsys, *LEARN, "--out", tmp_path / "run", "--record", ds)
    assert "already holds a dataset" in err
    assert not (tmp_path / "run").exists()  # config.json and task.json were written before the refusal


def test_a_learn_whose_rerun_file_is_refused_writes_no_run_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "x.rrd").mkdir()
    err = refused(capsys, *LEARN, "--out", tmp_path / "run", "--rerun", tmp_path / "x.rrd")
    assert "x.rrd" in err
    assert not (tmp_path / "run").exists()


def test_a_refused_overwrite_keeps_the_run_it_would_replace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert cli.main([*LEARN, "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    refused(capsys, *LEARN, "--out", out, "--overwrite", "--agent", "no-such-agent")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.fixture
def minari_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """An mc2d-standard dataset exported to a Minari root of this test (Minari's own, by its variable)."""
    root = tmp_path / "minari-root"
    root.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = tmp_path / "ds"
    record(RecordConfig(out=ds, task="mc2d-standard", agent="random", episodes=1, progress=False))
    assert (
        cli.main(["export", str(ds), "--to", "minari", "--name", "tests/refused-v0", "--root", str(root)])
        == 0
    )
    return "minari:tests/refused-v0"


def test_a_refused_learn_from_a_minari_source_leaves_no_minari_source(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], minari_source: str
) -> None:
    out = tmp_path / "run"
    # Refused after the import: no mapping from mc2d-standard to mc2d-highpower.
    rmax = ("--agent", "fitted-rmax", "--source", minari_source)
    err = refused(capsys, *LEARN, "--task", "mc2d-highpower", *rmax, "--out", out)
    assert "no built-in mapping" in err
    assert not out.exists()
    # Refused before it: the folder holds a dataset; the Minari dataset is not imported into it.
    out.mkdir()
    (out / "manifest.json").write_text("{}")
    err = refused(capsys, *LEARN, *rmax, "--out", out)
    assert "holds a dataset" in err and sorted(p.name for p in out.iterdir()) == ["manifest.json"]
