"""`timbrel experiment` as a subprocess: end to end, clear errors, and resuming after a kill."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.commands.experiment import ExperimentConfig, run_experiment
from pipeline.experiments.backends import BackendConfig
from pipeline.experiments.paper import SMOKE
from tests.conftest import TIMBREL, timbrel


def timbrel_experiment(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return timbrel("experiment", *args, timeout=timeout)


def test_smoke_experiment_end_to_end(tmp_path: Path) -> None:
    args = ("smoke", "--trials", "2", "--episodes", "3", "--workers", "1", "--out", str(tmp_path))
    out = timbrel_experiment(*args)
    assert out.returncode == 0, out.stderr
    assert "wrote" in out.stdout
    report = (tmp_path / "smoke" / "report.md").read_text()
    assert "## Claim by claim" in report and "Bang-bang" in report
    again = timbrel_experiment(*args)
    assert again.returncode == 0 and "6 of 6 trials already finished" in again.stdout


def test_bad_arguments_fail_in_one_line(tmp_path: Path) -> None:
    for args in (["fig9"], ["smoke", "--trials", "0"], ["smoke", "--address", "auto"]):
        out = timbrel_experiment(*args, "--out", str(tmp_path))
        assert out.returncode == 2, args
        assert out.stderr.startswith("timbrel experiment: error:"), out.stderr


def _markers(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("trial-*.json")}


@pytest.mark.parametrize("checkpoint", ["0", "0.05"])
def test_killed_experiment_resumes_without_redoing_finished_trials(tmp_path: Path, checkpoint: str) -> None:
    args = ["smoke", "--trials", "3", "--episodes", "30", "--workers", "1", "--out", str(tmp_path)]
    args += ["--checkpoint-seconds", checkpoint]
    folder = tmp_path / "smoke"
    proc = subprocess.Popen(
        [*TIMBREL, "experiment", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while len(_markers(folder)) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _markers(folder)
    assert 2 <= len(before) < 9, "the run was not killed mid-way"
    rerun = timbrel_experiment(*args)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(before)} of 9 trials already finished" in rerun.stdout
    after = _markers(folder)
    assert len(after) == 9
    assert all(after[k] == v for k, v in before.items())  # finished trials were not rewritten
    starts = {
        str(p.relative_to(folder)): len(p.read_text().splitlines()) for p in folder.rglob("trial-*.starts")
    }
    for key in before:
        assert starts[key.replace(".json", ".starts")] == 1
    assert sum(n - 1 for n in starts.values()) <= 1  # at most the trial in progress started twice
    for marker in after:
        assert json.loads((folder / marker).read_text())["episodes"] == 30
    # The resumed experiment's tables are those of an uninterrupted run.
    reference = ExperimentConfig(
        name="smoke", trials=3, episodes=30, out=tmp_path / "ref", backend=BackendConfig(workers=1)
    )
    run_experiment(SMOKE, reference)
    for marker in after:
        table = marker.replace(".json", ".parquet")
        ours = pq.read_table(folder / table, columns=["steps", "return"]).to_pydict()
        assert (
            ours == pq.read_table(tmp_path / "ref" / "smoke" / table, columns=["steps", "return"]).to_pydict()
        )


def _alive_descendants(root: int) -> set[int]:
    """Processes below `root` (Linux /proc), zombies excluded."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [root]
    while todo:
        for child in parents.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc to find the workers")
def test_a_killed_driver_leaves_no_process_behind(tmp_path: Path) -> None:
    args = [
        "smoke",
        "--trials",
        "4",
        "--episodes",
        "400",
        "--workers",
        "2",
        "--out",
        str(tmp_path),
    ]
    proc = subprocess.Popen(
        [*TIMBREL, "experiment", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while not list(tmp_path.rglob("*.partial.parquet")):  # the workers are in their trials
        assert proc.poll() is None and time.monotonic() < deadline, "no trial started"
        time.sleep(0.05)
    below = _alive_descendants(proc.pid)
    assert len(below) >= 2  # two workers (and multiprocessing's resource tracker)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 60
    while (left := {pid for pid in below if _alive(pid)}) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"still running after the driver was killed: {left}"


def test_every_paper_figure_runs_a_tiny_budget(tmp_path: Path) -> None:
    # A coarse 3^4 target grid and 2 target episodes keep the paper's conditions (and their real
    # 100-episode sources, most of the cost) cheap; 2 trials keep the t-tests. `all` in one results
    # folder records each source once and reuses Figure 3's no-transfer trials.
    coarse = ("--set", "grid_points=3")
    args = ("all", "--trials", "2", "--episodes", "2", "--out", str(tmp_path), *coarse)
    out = timbrel_experiment(*args, timeout=900)
    assert out.returncode == 0, out.stderr
    for name in ("fig3", "fig4a", "fig5a", "fig5b"):
        report = (tmp_path / name / "report.md").read_text()
        assert "## Claim by claim" in report and (tmp_path / name / "curves.png").exists()
        assert len(list((tmp_path / name).rglob("trial-*.json"))) == 2 * report.count(" | 2 | 2 |")


def test_only_runs_the_chosen_conditions(tmp_path: Path) -> None:
    args = ["smoke", "--trials", "1", "--episodes", "2", "--workers", "1", "--out", str(tmp_path)]
    out = timbrel_experiment(*args, "--only", "sarsa", "--only", "Bang-bang")
    assert out.returncode == 0, out.stderr
    assert sorted(p.parent.name for p in tmp_path.rglob("trial-*.json")) == ["bang-bang", "sarsa"]
    report = (tmp_path / "smoke" / "report.md").read_text()
    assert "| Random | random | mc2d-standard | none | 0 |" in report
    assert "not measured" in report  # the claim needs Random
    bad = timbrel_experiment(*args, "--only", "nope")
    assert bad.returncode == 2 and "has no condition nope" in bad.stderr
