"""Bad input to every command: one line on stderr naming the argument or path, exit status 2, no traceback.

Most cases call `pipeline.cli.main` in-process (it returns the exit status, usage errors included);
a few run the real command line, where rerun's native logging or a signal could add to stderr.
The dataset corruptions are in `tests/store/test_bad_input.py`.
"""

from __future__ import annotations

import errno
import json
import os
import sys
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.commands.options import show_progress
from tests.conftest import timbrel


def fails(capsys: pytest.CaptureFixture[str], *args: str | Path) -> str:
    """Run the CLI in-process; it must exit 2 with exactly one line on stderr and no traceback."""
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err and err.count("\n") == 0 and "Traceback" not in err, err
    return err


LEARN = ("learn", "--task", "mc2d-standard", "--episodes", "1")

# (arguments, words the one line must hold)
USAGE = [
    (("learn", "--out", "x", "--seed", "-1"), ["--seed", ">= 0", "-1"]),
    (("learn", "--out", "x", "--seed", "abc"), ["--seed", "'abc'"]),
    (("learn", "--out", "x", "--episodes", "0"), ["--episodes", ">= 1"]),
    (("learn", "--out", "x", "--trials", "0"), ["--trials", ">= 1"]),
    (("learn", "--out", ""), ["--out", "empty"]),
    (("learn", "--out", "x", "--checkpoint-seconds", "-1"), ["--checkpoint-seconds", "finite"]),
    (("learn", "--out", "x", "--checkpoint-seconds", "inf"), ["--checkpoint-seconds", "'inf'"]),
    (("learn", "--out", "x", "--checkpoint-seconds", "nan"), ["--checkpoint-seconds", "'nan'"]),
    (("learn", "--out", "x", "--resume", "--overwrite"), ["--overwrite", "--resume"]),
    (("learn", "--episodes", "3"), ["required", "--out"]),
    (("experiment", "smoke", "--trials", "0"), ["--trials", ">= 1"]),
    (("experiment", "smoke", "--episodes", "-3"), ["--episodes", "-3"]),
    (("experiment", "smoke", "--workers", "0"), ["--workers", ">= 1"]),
    (("experiment", "smoke", "--seed", "-5"), ["--seed", ">= 0"]),
    (("experiment", "smoke", "--checkpoint-seconds", "inf"), ["--checkpoint-seconds", "finite"]),
    (("experiment", "smoke", "--out", " "), ["--out", "empty"]),
    (("record", "--out", "x", "--episodes", "0"), ["--episodes", ">= 1"]),
    (("record", "--out", "x", "--seed", "-1"), ["--seed", ">= 0"]),
    (("record", "--out", ""), ["--out", "empty"]),
    (("demo", "--trials", "0"), ["--trials", ">= 1"]),
    (("demo", "--target-episodes", "0"), ["--target-episodes"]),
    (("demo", "--seed", "-2"), ["--seed"]),
    (("replay", "x.rrd", "--port", "0"), ["--port"]),
    (("replay", "x.rrd", "--port", "70000"), ["--port", "65534"]),
    (("bench", "--seed", "-1"), ["--seed"]),
    (("inspect", ""), ["empty"]),
    (("no-such-command",), ["invalid choice", "no-such-command"]),
]


@pytest.mark.parametrize(("args", "words"), USAGE, ids=[" ".join(a) for a, _ in USAGE])
def test_a_bad_argument_is_one_line_naming_it(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...], words: list[str]
) -> None:
    err = fails(capsys, *args)
    assert all(w in err for w in words), err
    assert "usage:" not in err


# --set values: refused by the agent's config before any episode runs (and before the folder is made).
SETS = [
    (("--set", "breadth=inf"), "breadth"),
    (("--set", "threshold=inf"), "threshold"),
    (("--set", "residual=nan"), "residual"),
    (("--set", "value_floor=-inf"), "value_floor"),
    (("--set", "v_max=inf"), "v_max"),
    (("--set", "min_fraction=nan"), "min_fraction"),
    (("--set", "grid_points=2.5"), "grid_points"),
    (("--set", "breadth="), "breadth"),
    (("--set", "=3"), "NAME=VALUE"),
    (("--set", "no_such_field=1"), "no_such_field"),
    (("--set", "points.x=200", "--set", "points.y=200", "--task", "mc3d"), "GiB of memory"),
    (("--agent", "sarsa", "--set", "alpha=inf"), "alpha"),
    (("--agent", "sarsa", "--set", "tiles_per_dim=0"), "tiles_per_dim"),
    (("--agent", "sarsa", "--set", "n_tilings=abc"), "n_tilings"),
    (("--agent", "sarsa", "--set", "clear_other_actions=maybe"), "clear_other_actions"),
    (("--agent", "sarsa", "--set", "tiles_per_dim=100000"), "GiB of memory"),
    (("--agent", "no-such-agent"), "no-such-agent"),
    (("--preset", "no-such-preset"), "no-such-preset"),
    (("--task", "no-such-task"), "no-such-task"),
    (("--mapping", "m.toml"), "--source"),
]


@pytest.mark.parametrize(("args", "word"), SETS, ids=[" ".join(a) for a, _ in SETS])
def test_a_bad_learn_option_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: tuple[str, ...], word: str
) -> None:
    out = tmp_path / "run"
    err = fails(capsys, *LEARN, "--out", out, *args)
    assert word in err, err
    assert not (out / "episodes.parquet").exists()


@pytest.mark.parametrize("value", ["inf", "1e308"])
def test_jump_sweeps_of_infinity_means_never_jump(tmp_path: Path, value: str) -> None:
    """The documented `inf` (and a finite value whose backups overflow) made int() raise OverflowError
    (a Numba compile on a cold cache: not under test_hostile.py's 20 s alarm)."""
    small = ("--set", "grid_points=3")
    args = ["learn", "--task", "mc2d-standard", "--episodes", "1", "--out", str(tmp_path), *small]
    assert cli.main([*args, "--set", f"jump_sweeps={value}"]) == 0


def test_a_grid_too_large_names_its_size_and_memory(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    err = fails(capsys, "learn", "--out", tmp_path / "r", "--set", "points.x=200", "--set", "points.y=200")
    assert "200x9x200x9 points x 5 actions" in err and "points.NAME" in err
    assert not (tmp_path / "r").exists()


def test_a_too_large_grid_is_refused_against_this_machines_memory(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The paper's grid (about 84 MiB with its temporaries) is refused on a machine of 10 MiB."""
    from pipeline import tasks
    from pipeline.agents import base
    from pipeline.agents.fitted_rmax.config import resolve_config
    from pipeline.agents.fitted_rmax.memory import model_bytes

    monkeypatch.setattr(base, "memory_bytes", lambda: 10 * 2**20)
    err = fails(capsys, "learn", "--out", tmp_path / "r", "--episodes", "1")
    spec = tasks.get_spec("mc3d")
    needed = model_bytes(spec, resolve_config(spec)[0], with_source=False)
    assert 80 * 2**20 < needed < 90 * 2**20  # the grid's tables, as `model_bytes` counts them
    assert "8x9x8x9 points" in err and f"{needed / 2**20:.1f} MiB of memory" in err and "10.0 MiB" in err


# The machine's state: paths that are files, folders that cannot be made, a full disk.
def test_out_under_a_file_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    err = fails(capsys, *LEARN, "--out", tmp_path / "f" / "run")
    assert str(tmp_path / "f" / "run") in err and "a file, not a folder" in err


def test_out_that_is_a_file_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    err = fails(capsys, *LEARN, "--out", tmp_path / "f")
    assert str(tmp_path / "f") in err and "a file, not a folder" in err


def test_record_out_under_a_file_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    err = fails(capsys, "record", "--episodes", "1", "--quiet", "--out", tmp_path / "f" / "ds")
    assert str(tmp_path / "f") in err


@pytest.mark.parametrize("where", ["/proc/timbrel-run", "/sys/timbrel-run"])
def test_out_where_no_folder_can_be_made_is_one_line(capsys: pytest.CaptureFixture[str], where: str) -> None:
    err = fails(capsys, *LEARN, "--out", where)
    assert where in err


@pytest.mark.parametrize(
    ("code", "words"),
    [
        (errno.ENOSPC, "disk is full"),
        (errno.EDQUOT, "quota"),
        (errno.EROFS, "read-only file system"),
        (errno.EACCES, "permission denied"),
    ],
)
def test_the_disk_refusing_a_write_is_one_line_naming_the_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int, words: str
) -> None:
    """Tests run as root on a roomy disk: the fault is injected where the run writes its table."""
    from pipeline.experiments import table

    def refuse(table: object, where: object) -> None:
        raise OSError(code, os.strerror(code), str(where))

    monkeypatch.setattr(table.pq, "write_table", refuse)
    err = fails(capsys, *LEARN, "--out", tmp_path / "run")
    assert str(tmp_path / "run") in err and words in err


@pytest.mark.parametrize("code", [errno.EACCES, errno.EROFS])
def test_a_folder_that_cannot_be_made_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int
) -> None:
    def refuse(self: Path, *args: object, **kwargs: object) -> None:
        raise OSError(code, os.strerror(code), str(self))

    monkeypatch.setattr(Path, "mkdir", refuse)
    err = fails(capsys, *LEARN, "--out", tmp_path / "run")
    assert str(tmp_path / "run") in err


def test_a_bug_still_shows_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only expected errors become one line: a programming error propagates."""

    def broken(args: object) -> int:
        raise TypeError("a bug")

    monkeypatch.setattr(cli, "cmd_tasks", broken)
    with pytest.raises(TypeError, match="a bug"):
        cli.main(["tasks"])


# Output folders that hold something else.
def test_learn_refuses_a_dataset_folder(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "manifest.json").write_text("{}")
    for extra in ((), ("--overwrite",)):
        err = fails(capsys, *LEARN, "--out", tmp_path, *extra)
        assert "holds a dataset" in err
    assert not (tmp_path / "episodes.parquet").exists()


def test_learn_refuses_another_run_unless_overwrite(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    assert cli.main([*LEARN, "--out", str(out)]) == 0
    before = (out / "episodes.parquet").read_bytes()
    err = fails(capsys, *LEARN, "--out", out, "--seed", "3")
    assert "already holds a run" in err and "--resume" in err and "--overwrite" in err
    assert (out / "episodes.parquet").read_bytes() == before
    err = fails(capsys, *LEARN, "--out", out, "--seed", "3", "--resume")
    assert "seed 0, not 3" in err
    assert cli.main([*LEARN, "--out", str(out), "--seed", "3", "--overwrite"]) == 0
    assert json.loads((out / "config.json").read_text())["learn"]["seed"] == 3


def test_learn_trials_refuses_a_folder_of_other_runs(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    (tmp_path / "summary.json").write_text("{}")
    err = fails(capsys, *LEARN, "--trials", "2", "--out", tmp_path)
    assert "summary.json" in err


@pytest.mark.parametrize("extra", [("--record", "ds"), ("--rerun", "run.rrd")])
def test_resume_refuses_what_it_cannot_continue(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, extra: tuple[str, str]
) -> None:
    err = fails(capsys, *LEARN, "--out", tmp_path / "r", "--resume", extra[0], tmp_path / extra[1])
    assert "--resume cannot continue" in err


# Recordings: missing, not a recording, empty, garbage, truncated.
@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real, whole recording of two bang-bang episodes."""
    from pipeline import tasks
    from pipeline.agents import make_agent
    from pipeline.core.loop import run_trial
    from replay import open_logger

    spec = tasks.get_spec("mc2d-standard")
    out = tmp_path_factory.mktemp("rrd") / "run.rrd"
    with open_logger(out, spec) as logger:
        for _ in run_trial(tasks.make(spec.id, seed=0), make_agent("bang-bang", spec, 0), 2, 0, [logger]):
            pass
    return out


def test_a_whole_recording_is_summarized(capsys: pytest.CaptureFixture[str], recording: Path) -> None:
    assert cli.main(["replay", str(recording), "--summary"]) == 0
    assert "2 episodes" in capsys.readouterr().out


@pytest.mark.parametrize("keep", [0.0, 0.001, 0.25, 0.5, 0.9, 0.999])
def test_a_truncated_recording_is_reported_as_truncated(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, recording: Path, keep: float
) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * keep)] if keep < 0.999 else data[:-1])
    err = fails(capsys, "replay", cut, "--summary")
    assert str(cut) in err
    assert "truncated" in err or "not a readable rerun recording" in err
    if len(cut.read_bytes()) > 100:
        assert "truncated" in err


@pytest.mark.parametrize(
    ("name", "content", "word"),
    [
        ("garbage.rrd", b"this is not a recording at all, not even close" * 10, "not a readable"),
        ("empty.rrd", b"", "not a readable"),
        ("notes.txt", b"hello", "not a rerun recording"),
    ],
)
def test_a_file_that_is_no_recording_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, name: str, content: bytes, word: str
) -> None:
    (tmp_path / name).write_bytes(content)
    err = fails(capsys, "replay", tmp_path / name, "--summary")
    assert str(tmp_path / name) in err and word in err


def test_a_missing_recording_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    err = fails(capsys, "replay", tmp_path / "none.rrd", "--summary")
    assert str(tmp_path / "none.rrd") in err


def test_replay_of_a_folder_that_is_no_dataset_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    (tmp_path / "f").write_text("x")
    err = fails(capsys, "replay", tmp_path, "--out", tmp_path / "f" / "x.rrd")
    assert str(tmp_path) in err


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real dataset of one random episode."""
    out = tmp_path_factory.mktemp("ds") / "ds"
    assert cli.main(["record", "--episodes", "1", "--quiet", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("where", ["/proc/timbrel.rrd", "FILE/x.rrd"])
def test_a_recording_that_cannot_be_written_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, dataset: Path, where: str
) -> None:
    (tmp_path / "FILE").write_text("x")
    rrd = where.replace("FILE", str(tmp_path / "FILE"))
    for args in (("replay", dataset, "--out", rrd), (*LEARN, "--out", tmp_path / "run", "--rerun", rrd)):
        err = fails(capsys, *args)
        assert rrd in err or str(tmp_path / "FILE") in err, err
    assert cli.main([*LEARN, "--out", str(tmp_path / "run")]) == 0  # the failed run left nothing in the way


def test_a_plot_that_cannot_be_written_is_one_line(capsys: pytest.CaptureFixture[str], dataset: Path) -> None:
    err = fails(capsys, "inspect", dataset, "--plot", dataset / "manifest.json" / "coverage.png")
    assert str(dataset / "manifest.json") in err and "a file" in err


# Progress bars: one flag, and none unless on a terminal.
@pytest.mark.parametrize("command", ["learn", "record", "demo", "experiment", "replay", "bench"])
def test_quiet_is_the_one_silence_flag(capsys: pytest.CaptureFixture[str], command: str) -> None:
    parser = cli.build_parser()
    base = {"learn": ["--out", "x"], "record": ["--out", "x"], "experiment": ["smoke"], "replay": ["x.rrd"]}
    args = parser.parse_args([command, *base.get(command, []), "--quiet"])
    assert args.quiet and not show_progress(args)
    assert cli.main([command, *base.get(command, []), "--no-progress"]) == 2  # 0.1's old name is gone
    assert cli.main([command, "--help"]) == 0
    shown = capsys.readouterr().out
    assert "--quiet" in shown and "--no-progress" not in shown


def test_progress_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    args = cli.build_parser().parse_args(["learn", "--out", "x"])
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    assert not show_progress(args)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert show_progress(args)


# The real command line: nothing but the one line reaches stderr (no native logs, no progress bars).
@pytest.mark.parametrize(
    "args",
    [("learn", "--out", "r", "--seed", "-1"), ("learn", "--out", "/proc/timbrel-run", "--episodes", "1")],
)
def test_the_command_line_prints_one_line(tmp_path: Path, args: tuple[str, ...]) -> None:
    done = timbrel(*args)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, (
        done.stderr
    )


def test_the_command_line_reports_a_truncated_recording_in_one_line(tmp_path: Path, recording: Path) -> None:
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2])
    done = timbrel("replay", cut, "--summary")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "truncated" in done.stderr and str(cut) in done.stderr


def test_a_piped_run_draws_no_progress_bar(tmp_path: Path) -> None:
    done = timbrel(*LEARN, "--out", tmp_path / "run")
    assert done.returncode == 0 and done.stderr == "", done.stderr
