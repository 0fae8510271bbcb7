"""`timbrel learn` loses no finished episode: its table is written as it goes, and `--resume` continues.

A run killed with kill -9 (a real subprocess) and then resumed writes the same table as one that ran
uninterrupted with the same seed (wall seconds aside); Ctrl-C and SIGTERM stop it the same way.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline import cli
from pipeline.commands.learn import LearnConfig, main
from tests.conftest import TIMBREL, start

RUN = ("learn", "--task", "mc2d-standard", "--seed", "1", "--quiet")
EPISODES = 8


def rows(table: Path) -> int:
    """Finished episodes in the run's table (0 before its first)."""
    try:
        return pq.read_metadata(table).num_rows
    except OSError:
        return 0


def start_and_wait(out: Path, episodes: int, until: int) -> subprocess.Popen[str]:
    """Start `timbrel learn` into `out`, return once its table holds `until` episodes."""
    proc = start(*RUN, "--episodes", str(episodes), "--out", str(out), "--checkpoint-seconds", "0.001")
    deadline = time.monotonic() + 600
    while rows(out / "episodes.parquet") < until:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run wrote no table"
        time.sleep(0.05)
    return proc


def table(out: Path) -> list[dict[str, object]]:
    """The run's table without wall seconds (which no two runs share)."""
    return pq.read_table(out / "episodes.parquet").drop(["seconds"]).to_pylist()


def test_a_run_killed_with_kill_9_resumes_to_the_uninterrupted_table(tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    main(LearnConfig(task="mc2d-standard", episodes=EPISODES, seed=1, out=reference, progress=False))
    out = tmp_path / "run"
    proc = start_and_wait(out, EPISODES, until=3)
    proc.kill()
    proc.wait()
    kept = table(out)
    assert 3 <= len(kept) < EPISODES, "the run ended before it could be killed"
    assert kept == table(reference)[: len(kept)]  # every finished episode is on disk, exactly
    assert (out / "episodes.ckpt.pkl").exists()
    assert cli.main([*RUN, "--episodes", str(EPISODES), "--out", str(out), "--resume"]) == 0
    assert table(out) == table(reference)
    assert not (out / "episodes.ckpt.pkl").exists() and (out / "curve.png").exists()


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_and_sigterm_keep_the_finished_episodes(tmp_path: Path, sig: int, status: int) -> None:
    out = tmp_path / "run"
    proc = start_and_wait(out, 50, until=1)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == status, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    n = rows(out / "episodes.parquet")
    assert f"keeps the {n} finished episodes" in err and "--resume" in err


def test_resuming_a_finished_run_reads_it_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli.main([*RUN, "--episodes", "2", "--out", str(out)]) == 0
    before = (out / "episodes.parquet").read_bytes()
    printed = capsys.readouterr().out
    assert cli.main([*RUN, "--episodes", "2", "--out", str(out), "--resume"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == printed.splitlines()[0]  # same episodes, steps, goals
    assert (out / "episodes.parquet").read_bytes() == before


def test_sigterm_stops_an_experiment_and_its_workers(tmp_path: Path) -> None:
    """Ctrl-C reaches the whole process group; SIGTERM only the driver, which stops its workers itself."""
    out = tmp_path / "results"
    proc = subprocess.Popen(
        [
            *TIMBREL,
            "experiment",
            "smoke",
            "--workers",
            "2",
            "--episodes",
            "5000",
            "--out",
            str(out),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 600
    while not list(out.rglob("*.partial.parquet")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no trial started"
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143 and err.strip() == "timbrel experiment: interrupted", err
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{pid}").exists() for pid in children) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [pid for pid in children if Path(f"/proc/{pid}").exists()]


def test_resuming_trials_continues_each_seed_and_rewrites_the_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "many"
    assert cli.main([*RUN, "--episodes", "2", "--trials", "2", "--out", str(out)]) == 0
    summary = (out / "summary.json").read_text()
    (out / "seed-1" / "episodes.parquet").unlink()  # as if seed 1 had been killed before its first episode
    assert cli.main([*RUN, "--episodes", "2", "--trials", "2", "--out", str(out), "--resume"]) == 0
    assert (out / "summary.json").read_text() == summary
    assert "seed-0: already finished" in capsys.readouterr().err
