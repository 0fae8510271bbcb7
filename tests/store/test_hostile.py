"""Hostile input to every command (issue 32): one line on stderr naming the file or argument, exit status 2,
no traceback, no hang; and no garbage that a checksum or a content check could catch passes.

Every case runs `pipeline.cli.main` in-process under a 20 s alarm (a FIFO opened for reading blocks until
a writer comes: the alarm turns a hang into a failure instead of a stuck suite). `COUNTS` tallies the
cases by family for docs/datasets.md.
"""

from __future__ import annotations

import json
import os
import signal
import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from pipeline import cli
from pipeline.tasks import get_spec
from pipeline.transfer.mapping import load_mapping

HANG_SECONDS = 20


@pytest.fixture(autouse=True)
def no_hang() -> Iterator[None]:
    """Fail a case that runs longer than `HANG_SECONDS` (a blocked open of a FIFO, a parser that spins)."""

    def hung(signum: int, frame: object) -> None:
        raise TimeoutError(f"hung for more than {HANG_SECONDS} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(HANG_SECONDS)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def refused(capsys: pytest.CaptureFixture[str], *args: str | Path, names: str | Path = "") -> str:
    """Run the CLI in-process: exit 2, exactly one line on stderr, no traceback, naming `names`."""
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err and err.count("\n") == 0 and "Traceback" not in err, err
    assert str(names) in err, err
    return err


# --- paths that are no regular file or folder, for every path argument ------------------------------------


def special(kind: str, where: Path) -> Path:
    """A FIFO, a socket or a character device."""
    if kind == "device":
        return Path("/dev/zero")
    path = where / f"special-{kind}.rrd"
    if kind == "fifo":
        os.mkfifo(path)
    else:
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(path))
        s.close()
    return path


PATH_ARGUMENTS: list[tuple[str, Callable[[Path, Path, Path], tuple[str | Path, ...]]]] = [
    # (name, (the special path, a scratch folder, a dataset) -> arguments)
    ("inspect DIR", lambda x, t, d: ("inspect", x)),
    ("verify DIR", lambda x, t, d: ("verify", x)),
    ("verify --repair DIR", lambda x, t, d: ("verify", "--repair", x)),
    ("convert DIR", lambda x, t, d: ("convert", x, "--to", "mcap")),
    ("export DIR", lambda x, t, d: ("export", x, "--to", "minari", "--root", t / "m")),
    ("export --root", lambda x, t, d: ("export", d, "--to", "minari", "--root", x)),
    ("import --out", lambda x, t, d: ("import", "minari:aa/b-v0", "--out", x)),
    ("import --root", lambda x, t, d: ("import", "minari:aa/b-v0", "--out", t / "o", "--root", x)),
    ("inspect --plot", lambda x, t, d: ("inspect", d, "--plot", x)),
    ("replay FILE", lambda x, t, d: ("replay", x, "--summary")),
    ("replay --out", lambda x, t, d: ("replay", d, "--out", x)),
    ("record --out", lambda x, t, d: ("record", "--episodes", "1", "--quiet", "--out", x)),
    ("record --rerun", lambda x, t, d: ("record", "--episodes", "1", "--out", t / "r", "--rerun", x)),
    ("learn --out", lambda x, t, d: ("learn", "--episodes", "1", "--out", x)),
    ("learn --mapping", lambda x, t, d: ("learn", "--out", t / "l", "--source", d, "--mapping", x)),
    ("learn --rerun", lambda x, t, d: ("learn", "--out", t / "l", "--rerun", x)),
    ("learn --record", lambda x, t, d: ("learn", "--out", t / "l", "--record", x)),
    ("learn --source", lambda x, t, d: ("learn", "--out", t / "l", "--source", x)),
    ("demo --out", lambda x, t, d: ("demo", "--out", x)),
    ("experiment --out", lambda x, t, d: ("experiment", "smoke", "--out", x)),
    ("summarize FOLDER", lambda x, t, d: ("summarize", x)),
    ("summarize --out", lambda x, t, d: ("summarize", t, "--out", x)),
    ("summarize --root", lambda x, t, d: ("summarize", t, "--root", x)),
    ("reproduce TRIAL", lambda x, t, d: ("reproduce", x)),
]
KINDS = {"fifo": "FIFO", "socket": "socket", "device": "character device"}


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("make", [m for _, m in PATH_ARGUMENTS], ids=[n for n, _ in PATH_ARGUMENTS])
def test_a_special_file_is_refused_up_front_as_what_it_is(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, datasets: dict[str, Path], make: Callable, kind: str
) -> None:
    x = special(kind, tmp_path)
    err = refused(capsys, *make(x, tmp_path, datasets["random2d"]), names=x)
    assert KINDS[kind] in err


FOLDER_FOR_A_FILE = [
    ("learn --mapping", lambda f, t, d: ("learn", "--out", t / "l", "--source", d, "--mapping", f)),
    ("learn --rerun", lambda f, t, d: ("learn", "--out", t / "l", "--rerun", f)),
    ("record --rerun", lambda f, t, d: ("record", "--out", t / "r", "--rerun", f)),
    ("inspect --plot", lambda f, t, d: ("inspect", d, "--plot", f)),
    ("replay --out", lambda f, t, d: ("replay", d, "--out", f)),
    ("summarize --out", lambda f, t, d: ("summarize", t, "--out", f)),
    ("reproduce TRIAL", lambda f, t, d: ("reproduce", f)),
]


@pytest.mark.parametrize("make", [m for _, m in FOLDER_FOR_A_FILE], ids=[n for n, _ in FOLDER_FOR_A_FILE])
def test_a_folder_where_a_file_is_expected_is_called_a_folder(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, datasets: dict[str, Path], make: Callable
) -> None:
    folder = tmp_path / "folder.rrd"
    folder.mkdir()
    err = refused(capsys, *make(folder, tmp_path, datasets["random2d"]), names=folder)
    assert "a folder, not a file" in err


@pytest.mark.parametrize(
    "args",
    [
        ("record", "--episodes", "1", "--quiet", "--out", "/"),
        ("record", "--episodes", "1", "--quiet", "--overwrite", "--out", "/"),
        ("learn", "--episodes", "1", "--out", "/"),
        ("learn", "--episodes", "1", "--out", "/tmp/.."),
        ("import", "minari:aa/b-v0", "--out", "/"),
        ("demo", "--out", "/"),
        ("experiment", "smoke", "--out", "/"),
    ],
    ids=lambda a: " ".join(a),
)
def test_the_file_system_root_is_no_output_folder(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...]
) -> None:
    err = refused(capsys, *args, names=args[-1])
    assert "file system's root" in err


@pytest.mark.parametrize("overwrite", [(), ("--overwrite",)], ids=["new", "overwrite"])
def test_record_refuses_a_folder_of_other_files(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, overwrite: tuple[str, ...]
) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    err = refused(
        capsys, "record", "--episodes", "1", "--quiet", "--out", tmp_path, *overwrite, names=tmp_path
    )
    assert "holds no dataset but other files (notes.txt" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("extra", [(), ("--overwrite",), ("--resume",)], ids=["new", "overwrite", "resume"])
def test_learn_refuses_a_folder_of_other_files(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, extra: tuple[str, ...]
) -> None:
    (tmp_path / "thesis.tex").write_text("mine")
    err = refused(capsys, "learn", "--episodes", "1", "--out", tmp_path, *extra, names=tmp_path)
    assert "holds no run but other files (thesis.tex" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.tex"]


@pytest.mark.parametrize("name", ["manifest.json", "tuples.parquet"])
@pytest.mark.parametrize("what", ["folder", "fifo", "device"])
def test_a_file_that_is_no_regular_file_is_named_as_what_it_is(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], what: str, name: str
) -> None:
    """The dataset folder is fine, but its manifest or data file is a folder, a FIFO or a device."""
    ds = copy("random2d")
    (ds / name).unlink()
    if what == "folder":
        (ds / name).mkdir()
    elif what == "fifo":
        os.mkfifo(ds / name)
    else:
        (ds / name).symlink_to("/dev/zero")
    err = refused(capsys, "inspect", ds, names=ds / name)
    assert {"folder": "a folder", "fifo": "a FIFO", "device": "a character device"}[what] in err
    assert "missing" not in err


# --- manifests: every field of its exact type, the counts against the data, no recursion -------------------


def _set(*keys: str | int, value: Any) -> Callable[[dict], None]:
    def change(data: dict) -> None:
        node = data
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value

    return change


def _drop(key: str) -> Callable[[dict], None]:
    return lambda data: data.pop(key)


MANIFESTS: list[tuple[str, Callable[[dict], None], str]] = [
    # (case, change to the manifest's JSON, words of the refusal)
    ("schema_version true", _set("schema_version", value=True), "schema version True (true/false)"),
    ("schema_version '1'", _set("schema_version", value="1"), "schema version '1' (a string)"),
    ("schema_version 1.0", _set("schema_version", value=1.0), "schema version 1.0 (a number)"),
    ("schema_version null", _set("schema_version", value=None), "schema version None (null)"),
    (
        "schema_version 3",
        _set("schema_version", value=3),
        "schema version 3, this timbrel reads versions 1 and 2",
    ),
    ("no schema_version", _drop("schema_version"), "schema version None"),
    ("complete 'yes'", _set("complete", value="yes"), "complete is a string"),
    ("complete 1", _set("complete", value=1), "complete is a whole number"),
    ("counts negative", _set("counts", "episodes", value=-2), "counts.episodes is -2, below 0"),
    ("counts float", _set("counts", "transitions", value=1000.5), "counts.transitions is a number"),
    ("counts bool", _set("counts", "goals", value=False), "counts.goals is true/false"),
    ("counts wrong episodes", _set("counts", "episodes", value=7), "its counts say 7 episodes"),
    ("counts wrong transitions", _set("counts", "transitions", value=3), "its counts say 3 transitions"),
    ("counts wrong goals", _set("counts", "goals", value=1), "its counts say 1 goals"),
    ("counts a list", _set("counts", value=[2, 1000, 0]), "counts is a list, not an object"),
    ("counts missing a key", lambda d: d["counts"].pop("goals"), "counts.goals is missing"),
    ("length a float", _set("episode_lengths", 0, value=500.0), "episode_lengths[0] is a number"),
    ("length a bool", _set("episode_lengths", 0, value=True), "episode_lengths[0] is true/false"),
    ("length zero", _set("episode_lengths", 1, value=0), "episode_lengths[1] is 0"),
    ("length negative", _set("episode_lengths", 1, value=-500), "episode_lengths[1] is -500"),
    ("length a string", _set("episode_lengths", 0, value="500"), "episode_lengths[0] is a string"),
    ("goal a number", _set("episode_goals", 0, value=0), "episode_goals[0] is a whole number"),
    ("goals too few", lambda d: d["episode_goals"].pop(), "episode_goals has 1 entries for 2"),
    ("lengths an object", _set("episode_lengths", value={"0": 500}), "episode_lengths is an object"),
    ("bytes negative", lambda d: next(iter(d["files"].values())).update(bytes=-1), "bytes is -1"),
    ("bytes a string", lambda d: next(iter(d["files"].values())).update(bytes="9"), "bytes is a string"),
    ("sha256 short", lambda d: next(iter(d["files"].values())).update(sha256="abc"), "not 64 hex digits"),
    ("agent a number", _set("agent", value=5), "agent is a whole number"),
    ("sessions an object", _set("sessions", value={}), "sessions is an object ({}), not a list"),
    ("session seed a string", _set("sessions", 0, "seed", value="0"), "sessions[0].seed is a string"),
    ("session seed negative", _set("sessions", 0, "seed", value=-1), "sessions[0].seed is -1"),
    ("formats twice", _set("formats", value=["parquet", "parquet"]), "name each format once"),
    ("format a number", _set("formats", value=[1]), "formats[0] is a whole number"),
    ("notes a string", _set("notes", value="repaired"), "notes is a string ('repaired'), not a list"),
    (
        "task a string",
        _set("task", value="mc2d-standard"),
        "task is a string ('mc2d-standard'), not an object",
    ),
    ("task step limit true", _set("task", "max_episode_steps", value=True), "max_episode_steps is true"),
    ("task discount a string", _set("task", "discount", value="high"), "task.discount is a string"),
    ("task discount 0", _set("task", "discount", value=0), "has discount 0.0, not in (0, 1]"),
    ("task success unknown", _set("task", "success", value="won"), "success 'won', not one of"),
    ("task reward range one", _set("task", "reward_range", value=[-1]), "not a [low, high] pair"),
    ("task reward range reversed", _set("task", "reward_range", value=[0, -1]), "reward range [0.0, -1.0]"),
    ("task range reversed", _set("task", "variables", 0, "high", value=-2.0), "has range [-1.2, -2.0]"),
    ("task range infinite", _set("task", "variables", 1, "low", value=-1e999), "has range [-inf"),
    ("task variable a list", _set("task", "variables", 0, value=[1, 2]), "variables[0] is a list"),
    ("task no actions", _set("task", "actions", value=[]), "needs 1 to 127 actions"),
    ("task action name a number", _set("task", "actions", 0, "name", value=1), "actions[0].name is a whole"),
    ("task goal unknown", _set("task", "goal", value=[["z", 0.5]]), "goal names z"),
    ("task period 0", _set("task", "variables", 0, "period", value=0), "has period 0.0"),
    ("task mc3d with 2 variables", _set("task", "id", value="mc3d"), "contradicts itself"),
    ("task gym id of mc3d", _set("task", "gym_id", value="timbrel/MountainCar3D-v0"), "contradicts itself"),
    ("a list", lambda d: None, "is a list, not an object"),
]


@pytest.mark.parametrize("command", ["inspect", "verify"])
@pytest.mark.parametrize(("change", "words"), [c[1:] for c in MANIFESTS], ids=[c[0] for c in MANIFESTS])
def test_a_manifest_of_wrong_types_or_counts_is_refused(
    capsys: pytest.CaptureFixture[str],
    copy: Callable[[str], Path],
    change: Callable[[dict], None],
    words: str,
    command: str,
) -> None:
    ds = copy("random2d")
    path = ds / "manifest.json"
    data = json.loads(path.read_text())
    change(data)
    if words.startswith("is a list"):
        data = [data]
    path.write_text(json.dumps(data))
    err = refused(capsys, command, ds, names=path)
    assert words in err, err


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("nested arrays", "[" * 100_000 + "]" * 100_000),
        ("nested objects", '{"a":' * 100_000 + "1" + "}" * 100_000),
        ("nested inside a field", '{"schema_version": 1, "task": ' + "[" * 5000 + "]" * 5000 + "}"),
        ("not UTF-8", "\udcff"),
        ("empty", ""),
    ],
)
def test_a_manifest_nested_too_deep_or_unreadable_is_one_line(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], name: str, text: str
) -> None:
    ds = copy("random2d")
    (ds / "manifest.json").write_bytes(text.encode("utf-8", "surrogateescape"))
    for command in ("inspect", "verify", "convert"):
        extra = ("--to", "mcap") if command == "convert" else ()
        refused(capsys, command, ds, *extra, names=ds / "manifest.json")


# --- --set: derived values -------------------------------------------------------------------------------


DERIVED = [
    # (--set, words): values that pass their own range check but not what the learner derives from them
    ("breadth=1e308", "b^2"),
    ("breadth=1e200", "b^2"),
    ("breadth=1e-200", "b^2"),
    ("breadth=1e-170", "b^2"),
    ("min_weight=1e-320", "its reciprocal overflows"),
    ("grid_points=99999999999999999999", "below 2**63"),
    ("max_source_instances=100000000000000000000", "below 2**63"),
    ("max_backups=-99999999999999999999", "below 2**63"),
]


@pytest.mark.parametrize(("option", "words"), DERIVED, ids=[o for o, _ in DERIVED])
def test_a_value_whose_derived_values_overflow_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, option: str, words: str
) -> None:
    out = tmp_path / "run"
    name = option.split("=")[0]
    err = refused(capsys, "learn", "--episodes", "1", "--out", out, "--set", option, names=name)
    assert words in err
    assert not (out / "episodes.parquet").exists()


# --- mapping files: FIFOs, depth, encoding -----------------------------------------------------------------

MAPPINGS = {
    "arrays 5,000 deep": "x = " + "[" * 5000 + "]" * 5000 + "\n",
    "inline tables 5,000 deep": "x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n",
    "not UTF-8": "\udcff\n",
    "not TOML": "source_task = \n",
}


@pytest.mark.parametrize("name", list(MAPPINGS))
def test_a_mapping_file_that_cannot_be_parsed_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, datasets: dict[str, Path], name: str
) -> None:
    path = tmp_path / "mapping.toml"
    path.write_bytes(MAPPINGS[name].encode("utf-8", "surrogateescape"))
    with pytest.raises(ValueError, match=f"mapping {path}: "):
        load_mapping(path, get_spec("mc2d-standard"), get_spec("mc3d"))
    if name.endswith("deep"):  # and through the command line, before any episode runs
        out = tmp_path / "run"
        args = ("learn", "--episodes", "1", "--source", datasets["random2d"], "--mapping", path)
        refused(capsys, *args, "--out", out, names=path)
        assert not (out / "episodes.parquet").exists()


def test_a_mapping_that_became_a_fifo_after_parsing_is_refused_where_it_is_opened(tmp_path: Path) -> None:
    path = tmp_path / "mapping.toml"
    os.mkfifo(path)
    with pytest.raises(ValueError, match="a FIFO"):
        load_mapping(path, get_spec("mc2d-standard"), get_spec("mc3d"))


# --- messages that say what is wrong ----------------------------------------------------------------------


def test_a_plot_named_without_a_suffix_prints_the_file_it_writes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, datasets: dict[str, Path]
) -> None:
    capsys.readouterr()
    assert cli.main(["inspect", str(datasets["random2d"]), "--plot", str(tmp_path / "runs")]) == 0
    assert f"coverage plot: {tmp_path / 'runs.png'}" in capsys.readouterr().out
    assert (tmp_path / "runs.png").is_file() and not (tmp_path / "runs").exists()
    refused(capsys, "inspect", datasets["random2d"], "--plot", tmp_path / "runs.xyz", names="runs.xyz")


def test_a_missing_end_flag_is_called_missing(capsys: pytest.CaptureFixture[str], copy: Callable) -> None:
    import pyarrow as pa

    from tests.store.test_bad_input import rewrite_parquet

    ds = copy("random2d")

    def unflag(t: pa.Table) -> pa.Table:
        flags = t.column("truncated").to_numpy().copy()
        flags[499] = False  # the first episode's last row
        return t.set_column(7, "truncated", pa.array(flags))

    path = rewrite_parquet(ds, unflag)
    err = refused(capsys, "inspect", ds, names=path)
    assert "last row is neither terminated nor truncated (a flag is missing) at row 499" in err


# --- JSON a command reads besides the manifest: nested too deep ------------------------------------------

DEEP = "[" * 100_000 + "]" * 100_000


def test_a_done_marker_nested_too_deep_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    marker = tmp_path / "trial-00.json"
    marker.write_text(DEEP)
    assert "nest more than" in refused(capsys, "reproduce", marker, names=marker)


def test_a_run_config_nested_too_deep_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(DEEP)
    (run / "episodes.parquet").write_bytes(b"")
    err = refused(capsys, "learn", "--episodes", "1", "--out", run, "--resume", names=run / "config.json")
    assert "nest more than" in err


def test_file_metadata_nested_too_deep_is_one_line(
    capsys: pytest.CaptureFixture[str], copy: Callable
) -> None:
    """Metadata inside a data file (its checksum made to match): the file is named, no RecursionError."""
    import pyarrow.parquet as pq

    from pipeline.store.manifest import FileEntry, read_manifest, sha256, write_manifest

    ds = copy("random2d")
    path = ds / "tuples.parquet"
    table = pq.read_table(path)
    meta = {**(table.schema.metadata or {}), b"timbrel.manifest": DEEP.encode()}
    pq.write_table(table.replace_schema_metadata(meta), path)
    m = read_manifest(ds)
    files = {**m.files, path.name: FileEntry("parquet", path.stat().st_size, sha256(path))}
    write_manifest(ds, m.__class__(**{**m.__dict__, "files": files}))
    for command in ("inspect", "verify"):
        assert "nest more than" in refused(capsys, command, ds, names=path)


# --- the real command line: no hang, one line -------------------------------------------------------------


@pytest.mark.parametrize(
    "make",
    [
        lambda fifo, d: (
            "learn",
            "--episodes",
            "1",
            "--source",
            d,
            "--mapping",
            fifo,
            "--out",
            fifo.parent / "r",
        ),
        lambda fifo, d: ("record", "--episodes", "1", "--out", fifo),
        lambda fifo, d: ("replay", fifo, "--summary"),
    ],
    ids=["learn --mapping FIFO", "record --out FIFO", "replay FIFO"],
)
def test_the_command_line_refuses_a_fifo_without_hanging(
    tmp_path: Path, datasets: dict[str, Path], make: Callable
) -> None:
    from tests.conftest import timbrel

    fifo = special("fifo", tmp_path)
    done = timbrel(*make(fifo, datasets["random2d"]), timeout=HANG_SECONDS)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert str(fifo) in done.stderr and "FIFO" in done.stderr


def test_the_python_api_refuses_a_fifo_where_it_would_write(
    tmp_path: Path, datasets: dict[str, Path]
) -> None:
    """Not only the command line: the writers a library user calls check the path too."""
    from pipeline.store import DatasetError, open_dataset
    from pipeline.store.inspect import plot_coverage
    from replay import open_logger

    plot = tmp_path / "plot.png"
    os.mkfifo(plot)
    with pytest.raises(DatasetError, match="a FIFO"):
        plot_coverage(open_dataset(datasets["random2d"]), plot)
    with pytest.raises(ValueError, match="a FIFO"):
        open_logger(special("fifo", tmp_path), get_spec("mc2d-standard"))
