"""Every CLI command as a subprocess."""

from __future__ import annotations

import subprocess
import sys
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
    assert "north" in out.stdout and "truncated" in out.stdout  # mc3d's actions, CartPole's success rule


def test_demo_records_transfers_compares_and_replays(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    coarse = ("--set", "grid_points=3")  # a coarse target: a fast test
    args = ("--out", str(out), "--source-episodes", "3", "--target-episodes", "2", "--trials", "1", *coarse)
    done = timbrel("demo", *args, "--quiet")
    assert done.returncode == 0, done.stderr
    assert "no transfer" in done.stdout and "TIMBREL" in done.stdout and "ms/step" in done.stdout
    assert "the gain is small" in done.stdout and "docs/reproduction.md" in done.stdout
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


def test_the_cli_lists_every_task_and_agent_without_importing_them() -> None:
    from pipeline.agents import AGENTS
    from pipeline.cli.args import AGENT_NAMES, TASK_IDS
    from pipeline.tasks import SPECS

    assert tuple(SPECS) == TASK_IDS and tuple(sorted(AGENTS)) == AGENT_NAMES


def test_help_and_version_import_neither_numpy_nor_gymnasium() -> None:
    code = (
        "import sys\n"
        "from pipeline import cli\n"
        "try:\n"
        "    cli.main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = sorted(m for m in ('numpy', 'gymnasium', 'numba', 'pyarrow') if m in sys.modules)\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "HEAVY []" in out.stdout
