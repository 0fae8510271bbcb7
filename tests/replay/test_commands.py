"""`timbrel replay` as a subprocess, the viewer command line, and runs without rerun."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

import pipeline
from pipeline.agents.simple import BangBangAgent
from pipeline.bench.table import BenchConfig
from pipeline.core.loop import run_trial
from replay import open_logger
from replay.viewer import read_summary, viewer_command
from tests.conftest import timbrel


def write_run(path: Path, episodes: int = 2) -> None:
    task = pipeline.tasks.get_spec("mc2d-standard")
    with open_logger(path, task) as logger:
        list(run_trial(pipeline.tasks.make(task.id, seed=0), BangBangAgent(task), episodes, 0, [logger]))


def test_replay_summary_reads_a_recording(rrd: Callable[[str], Path]) -> None:
    path = rrd("run.rrd")
    write_run(path)
    out = timbrel("replay", str(path), "--summary")
    assert out.returncode == 0, out.stderr
    assert "2 episodes, 412 steps" in out.stdout
    assert "/mountain/car" in out.stdout


def test_replay_errors_are_one_line(tmp_path: Path) -> None:
    out = timbrel("replay", str(tmp_path / "missing.rrd"))
    assert out.returncode == 2
    assert "no such recording" in out.stderr and out.stderr.count("\n") == 1
    out = timbrel("replay", str(tmp_path))
    assert out.returncode == 2 and "--out FILE.rrd" in out.stderr
    (tmp_path / "notes.txt").write_text("x")
    out = timbrel("replay", str(tmp_path / "notes.txt"))
    assert out.returncode == 2 and "not a rerun recording" in out.stderr
    out = timbrel("replay", str(tmp_path), "--out", str(tmp_path / "out.rrd"))
    assert out.returncode == 2 and out.stderr.startswith("timbrel replay: error:")


def test_viewer_command_serves_the_web_viewer_on_localhost_only(tmp_path: Path) -> None:
    native = viewer_command(tmp_path / "run.rrd")
    assert Path(native[0]).name == "rerun" and native[-1] == str(tmp_path / "run.rrd")
    web = viewer_command(tmp_path / "run.rrd", web=True, port=9200)
    assert web[web.index("--bind") + 1] == "127.0.0.1"
    assert web[web.index("--web-viewer-port") + 1] == "9200"
    assert "--serve-web" in web


def test_a_run_without_the_logger_never_imports_rerun() -> None:
    code = (
        "import sys, pipeline, pipeline.cli\n"
        "from pipeline.agents.simple import BangBangAgent\n"
        "from pipeline.core.loop import run_trial\n"
        "task = pipeline.tasks.get_spec('mc2d-standard')\n"
        "list(run_trial(pipeline.tasks.make(task.id, seed=0), BangBangAgent(task), 2, 0))\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_bindings', 'replay')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_bench_replay_runs_quick(rrd: Callable[[str], Path]) -> None:
    from pipeline.bench.rerun import measure
    from pipeline.bench.table import load_benches

    assert "replay" in load_benches()
    paths = [rrd("bench-fitted-rmax.rrd"), rrd("bench-bang-bang.rrd")]  # kept for `rerun rrd verify`
    rows = measure(BenchConfig(quick=True), paths[0].parent)
    assert [r.bench for r in rows] == ["replay"] * 4
    assert "fitted-rmax" in rows[0].what and "bang-bang" in rows[2].what
    assert all(r.ours > 0 and r.baseline > 0 and not r.higher_is_better for r in rows)
    assert all(p.is_file() for p in paths)
    assert "/plane/value" in read_summary(paths[0]).rows  # Fitted R-MAX's value view is logged


@pytest.mark.parametrize("task_id", ["mc2d-nogoal", "mc2d-highpower"])
def test_every_2d_task_records(task_id: str, rrd: Callable[[str], Path]) -> None:
    path = rrd(f"{task_id}.rrd")
    task = pipeline.tasks.get_spec(task_id)
    with open_logger(path, task) as logger:
        list(run_trial(pipeline.tasks.make(task_id, seed=0), BangBangAgent(task), 1, 0, [logger]))
    assert logger.episodes == 1
