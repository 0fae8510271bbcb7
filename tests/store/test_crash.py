"""kill -9 a real `timbrel record` mid-run; `timbrel verify --repair` must recover every finished episode."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from pipeline.commands.record import RecordConfig, record
from pipeline.store import STORAGES, open_dataset
from pipeline.store.manifest import read_manifest
from pipeline.store.repair import repair
from pipeline.store.verify import verify
from tests.conftest import TIMBREL, start, timbrel


def finished_episodes(folder: Path) -> dict[str, int]:
    """Episodes each format's journal holds whole right now (read while the recorder writes)."""
    if not (folder / "manifest.json").is_file():
        return {}
    task = read_manifest(folder).task
    counts = {}
    for name, storage in STORAGES.items():
        journal = folder / storage.journal
        if journal.is_file():
            t = storage.recover(journal, task)
            counts[name] = int(t.episode[-1]) + 1 if len(t) else 0
    return counts


def start_long_recording(out: Path) -> subprocess.Popen[bytes]:
    """A real `timbrel record` of 100,000 random mc2d-nogoal episodes (seed 3) into `out`, to be killed."""
    args = ["record", "--task", "mc2d-nogoal", "--agent", "random", "--episodes", "100000", "--seed", "3"]
    return subprocess.Popen(
        [*TIMBREL, *args, "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def test_kill_9_mid_recording_loses_only_the_episode_in_progress(tmp_path: Path) -> None:
    out = tmp_path / "crashed"
    proc = start_long_recording(out)
    try:
        deadline = time.monotonic() + 120
        seen: dict[str, int] = {}
        while min(seen.values(), default=0) < 3:
            assert proc.poll() is None, "the recorder exited on its own"
            assert time.monotonic() < deadline, f"no 3 finished episodes after 120 s: {seen}"
            time.sleep(0.05)
            seen = finished_episodes(out)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    left = finished_episodes(out)  # what the journals hold after the kill
    assert min(left.values()) >= min(seen.values())
    assert max(left.values()) - min(left.values()) <= 1  # the formats flush one after the other

    unrepaired = timbrel("inspect", out)
    assert unrepaired.returncode == 2 and "incomplete dataset" in unrepaired.stderr
    assert "timbrel verify --repair" in unrepaired.stderr

    repaired = timbrel("verify", "--repair", out)
    assert repaired.returncode == 0, repaired.stderr
    ds = open_dataset(out)
    n = max(left.values())
    assert ds.manifest.complete and ds.manifest.episodes == n and ds.manifest.transitions == 500 * n
    assert "repaired" in ds.manifest.notes[-1]
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "tuples.mcap", "tuples.parquet"]

    # The recovered episodes are exactly those of an uninterrupted run with the same seed.
    record(RecordConfig(out=tmp_path / "ref", task="mc2d-nogoal", episodes=n, seed=3, progress=False))
    reference = open_dataset(tmp_path / "ref").arrays()
    assert ds.arrays(format="parquet").equals(reference)
    assert ds.arrays(format="mcap").equals(reference)


def test_ctrl_c_leaves_an_incomplete_dataset_and_says_how_to_repair(tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    proc = start(
        "record",
        "--episodes",
        "100000",
        "--out",
        str(out),
        "--quiet",
    )
    deadline = time.monotonic() + 120
    while min(finished_episodes(out).values(), default=0) < 2:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # a hang: fail with every thread's stack (faulthandler in cli.py)
        alive = proc.poll() is None  # False: it exited, and something else holds its pipes open
        proc.send_signal(signal.SIGUSR1)
        time.sleep(2)
        proc.kill()
        _, err = proc.communicate(timeout=10)
        raise AssertionError(f"no exit after SIGINT (running: {alive}); stderr, threads:\n{err}") from None
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "Traceback" not in err, err
    assert "recording interrupted" in err and f"timbrel verify --repair {out}" in err
    assert not read_manifest(out).complete
    assert timbrel("verify", "--repair", out).returncode == 0
    assert open_dataset(out).manifest.episodes >= 2


def test_a_crash_between_removing_a_file_and_renaming_its_replacement_loses_nothing(
    copy: Callable[[str], Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A rewrite renames the old final files aside before it renames the new ones in (`commit.swap_in`).

    A repair that rewrites the Parquet file from itself (the MCAP file is the damaged one) dies in
    that moment: the only whole copy is then `tuples.parquet.tmp`, and the next repair must use it.
    """
    folder = copy("random2d")
    before = open_dataset(folder).arrays()
    mcap = folder / "tuples.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])

    real = os.replace

    def crash(src: Path, dst: Path) -> None:
        if Path(dst).name == "tuples.parquet":
            raise KeyboardInterrupt  # after the old one was renamed aside
        real(src, dst)

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        repair(folder)
    monkeypatch.undo()
    assert not (folder / "tuples.parquet").exists()
    assert (folder / "tuples.parquet.tmp").is_file()
    _, what = repair(folder)
    assert "parquet tuples.parquet.tmp" in what
    assert open_dataset(folder).arrays().equals(before)
    assert all(c.ok for c in verify(folder))
