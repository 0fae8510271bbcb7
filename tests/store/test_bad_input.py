"""Every bad input of the issue: a one-line error naming the file and what to do, a non-zero exit."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline import cli, tasks
from pipeline.store import STORAGES, DatasetError, open_dataset
from pipeline.store.manifest import FileEntry, read_manifest, sha256, write_manifest
from tests.conftest import timbrel

FILENAMES = sorted(s.filename for s in STORAGES.values())
"""Every format's data file (the tests run over the storage registry)."""


def fails(capsys: pytest.CaptureFixture[str], *args: str | Path) -> str:
    """Run the CLI in-process; it must exit 2 with exactly one line on stderr and no traceback."""
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.count("\n") == 0 and "Traceback" not in err, err
    return err


def rewrite_parquet(folder: Path, change: Callable[[pa.Table], pa.Table]) -> Path:
    """Replace tuples.parquet by `change(table)` and record its new checksum, as if it were genuine."""
    path = folder / "tuples.parquet"
    table = pq.read_table(path)
    pq.write_table(change(table).replace_schema_metadata(table.schema.metadata), path)
    m = read_manifest(folder)
    files = {**m.files, path.name: FileEntry("parquet", path.stat().st_size, sha256(path))}
    write_manifest(folder, m.__class__(**{**m.__dict__, "files": files}))
    return path


def test_missing_manifest(capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]) -> None:
    ds = copy("random2d")
    (ds / "manifest.json").unlink()
    for command in ("inspect", "verify"):
        err = fails(capsys, command, ds)
        assert f"{ds / 'manifest.json'}: missing" in err and "timbrel record" in err


@pytest.mark.parametrize("name", FILENAMES)
def test_truncated_file_is_refused_then_repaired_from_the_other_format(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], name: str
) -> None:
    ds = copy("goal")
    before = open_dataset(ds).arrays()
    data = (ds / name).read_bytes()
    (ds / name).write_bytes(data[: len(data) // 2])
    for command in ("inspect", "verify"):
        err = fails(capsys, command, ds)
        assert str(ds / name) in err and "truncated" in err and "--repair" in err
    fmt = name.split(".")[1]
    with pytest.raises(DatasetError, match="truncated"):
        open_dataset(ds).arrays(format=fmt)
    assert cli.main(["verify", "--repair", str(ds)]) == 0
    assert "kept 3 episodes" in capsys.readouterr().out
    assert open_dataset(ds).arrays(format=fmt).equals(before)


@pytest.mark.parametrize("name", FILENAMES)
def test_truncated_file_alone_is_a_clear_error_not_a_crash(copy: Callable[[str], Path], name: str) -> None:
    """Without the manifest's size check, the format reader itself says the file is unreadable."""

    ds = copy("goal")
    storage = next(s for s in STORAGES.values() if s.filename == name)
    data = (ds / name).read_bytes()
    (ds / name).write_bytes(data[: len(data) - 40])
    with pytest.raises(DatasetError, match=r"not a readable .* truncated"):
        storage.read(ds / name, read_manifest(ds).task)


def test_checksum_mismatch(capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]) -> None:
    ds = copy("random2d")
    path = ds / "tuples.mcap"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, one byte changed
    path.write_bytes(bytes(data))
    err = fails(capsys, "verify", ds)
    assert f"{path}: checksum mismatch" in err and "--repair" in err
    with pytest.raises(DatasetError, match="checksum mismatch"):
        open_dataset(ds).arrays(format="mcap")
    assert open_dataset(ds).arrays(format="parquet").n_dims == 2  # the other file is intact


def test_unknown_schema_version(capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]) -> None:
    ds = copy("random2d")
    data = json.loads((ds / "manifest.json").read_text())
    data["schema_version"] = 3
    (ds / "manifest.json").write_text(json.dumps(data))
    for command in ("inspect", "verify"):
        err = fails(capsys, command, ds)
        assert "manifest.json: schema version 3, this timbrel reads versions 1 and 2" in err


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda t: t.set_column(3, "action", t.column("action").cast(pa.int64())),
            "column 'action' has type int64",
        ),
        (lambda t: t.drop_columns(["reward"]), "columns are episode, step, state, action, next_state"),
        (
            lambda t: t.set_column(2, "state", t.column("state").cast(pa.list_(pa.float64()))),
            "column 'state' has type list<",
        ),
    ],
    ids=["type", "missing-column", "variable-size-list"],
)
def test_parquet_with_other_columns_or_types(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], change: Callable, message: str
) -> None:
    ds = copy("random2d")
    path = rewrite_parquet(ds, change)
    err = fails(capsys, "inspect", ds)
    assert str(path) in err and message in err and "timbrel convert" in err


def test_nan_in_a_state(capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]) -> None:
    ds = copy("random2d")

    def poison(t: pa.Table) -> pa.Table:
        state = t.column("state").combine_chunks()
        values = state.values.to_numpy().copy()
        values[2 * 17 + 1] = np.nan  # row 17, x_dot
        return t.set_column(2, "state", pa.FixedSizeListArray.from_arrays(pa.array(values), 2))

    path = rewrite_parquet(ds, poison)
    err = fails(capsys, "inspect", ds)
    assert str(path) in err and "state is not finite" in err and "row 17" in err
    with pytest.raises(DatasetError, match="state is not finite"):
        open_dataset(ds).arrays()


def test_output_folder_holding_a_dataset(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    args = ["record", "--episodes", "1", "--quiet", "--out", str(ds)]
    err = fails(capsys, *args)
    assert f"{ds} already holds a dataset" in err and "--append" in err and "--overwrite" in err
    assert open_dataset(ds).manifest.episodes == 2  # untouched
    assert cli.main([*args, "--overwrite"]) == 0
    assert open_dataset(ds).manifest.episodes == 1


def test_append_to_a_dataset_of_another_task(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    err = fails(
        capsys,
        "record",
        "--task",
        "mc3d",
        "--episodes",
        "1",
        "--seed",
        "5",
        "--append",
        "--quiet",
        "--out",
        ds,
    )
    assert f"cannot append to dataset {ds}: it holds task mc2d-standard, this run is task mc3d" in err
    err = fails(capsys, "record", "--episodes", "1", "--append", "--quiet", "--out", ds)  # same seed again
    assert "seed 0 is already in it" in err
    assert open_dataset(ds).manifest.episodes == 2


def test_bad_input_exits_non_zero_from_a_real_subprocess(copy: Callable[[str], Path]) -> None:
    ds = copy("random2d")
    (ds / "manifest.json").unlink()
    out = timbrel("inspect", ds)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "Traceback" not in out.stderr
    assert "manifest.json: missing" in out.stderr


def test_repair_prefers_the_copy_that_still_matches_its_checksum(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("goal")
    original = open_dataset(ds).arrays()
    path = ds / "tuples.parquet"
    table = pq.read_table(path)
    reward = table.column("reward").to_numpy().copy()
    reward[5] = 123.0  # a readable, plausible, wrong file
    pq.write_table(table.set_column(4, "reward", pa.array(reward)), path)
    err = fails(capsys, "verify", ds)
    assert str(path) in err
    assert cli.main(["verify", "--repair", str(ds)]) == 0
    assert "from mcap tuples.mcap" in capsys.readouterr().out
    assert open_dataset(ds).arrays(format="parquet").equals(original)


def test_output_path_that_is_a_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    err = fails(capsys, "record", "--episodes", "1", "--quiet", "--out", str(target))
    assert f"{target}: exists and is not a folder" in err
    assert target.read_text() == "mine"


def test_a_schema_1_dataset_reads_as_the_task_it_was(copy: Callable[[str], Path]) -> None:
    """Version 1 stored a Mountain Car task with its physics inline; it reads as today's spec."""
    ds = copy("random2d")
    data = json.loads((ds / "manifest.json").read_text())
    spec = tasks.get_spec(data["task"]["id"])
    v1 = {
        "id": spec.id, "gym_id": spec.gym_id,
        "variables": [{"name": v.name, "low": v.low, "high": v.high, "unit": v.unit} for v in spec.variables],
        "actions": [{"name": a.name, "push": [0.0]} for a in spec.actions],
        "force": 0.0007, "goal": None if spec.goal is None else [list(g) for g in spec.goal],
        "max_episode_steps": 500, "gravity": 0.0025, "start": [-0.5, 0.0], "start_noise": 0.005,
        "walls": "left", "reward": -1.0, "description": spec.description,
    }  # fmt: skip
    data["schema_version"], data["task"] = 1, v1
    (ds / "manifest.json").write_text(json.dumps(data))
    opened = open_dataset(ds)
    assert opened.manifest.task == spec and opened.manifest.schema_version == 1
    assert cli.main(["verify", str(ds)]) == 0
