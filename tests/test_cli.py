"""Every CLI command as a subprocess."""

from __future__ import annotations

import subprocess
import sys

import pipeline


def timbrel(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True, timeout=300
    )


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


def test_demo_runs_every_task() -> None:
    out = timbrel("demo")
    assert out.returncode == 0, out.stderr
    for task_id in pipeline.tasks.SPECS:
        assert task_id in out.stdout
    assert "not reached" in out.stdout  # mc2d-nogoal


def test_unknown_command_fails() -> None:
    out = timbrel("frobnicate")
    assert out.returncode != 0
