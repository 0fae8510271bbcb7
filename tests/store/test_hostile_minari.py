"""Hostile Minari datasets and recordings (issue 32): what an import or a replay refuses, in one line.

An export edited after the fact (a reward, an observation, an action, a flag), in either Minari format, is
refused by the checksum `timbrel export` stores; with that checksum removed too, by the content checks
`verify` runs; metadata that contradicts itself is refused; a damaged HDF5 or Arrow file is named. No case
writes a dataset. A `.rrd` with flipped bits is refused by the checksum beside it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc
import pytest

from pipeline import cli
from tests.store.test_hostile import no_hang, refused

__all__ = ["no_hang"]  # the autouse 20 s alarm of test_hostile.py, here too


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory, datasets: dict[str, Path]) -> dict[str, Path]:
    """The `goal` dataset exported once per Minari format (tests edit copies)."""
    root = tmp_path_factory.mktemp("exports")
    for fmt in ("hdf5", "arrow"):
        args = [
            "export",
            str(datasets["goal"]),
            "--to",
            "minari",
            "--root",
            str(root),
            "--name",
            f"tt/{fmt}-v0",
        ]
        assert cli.main([*args, "--data-format", fmt]) == 0
    return {fmt: root / "tt" / f"{fmt}-v0" for fmt in ("hdf5", "arrow")}


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return tmp_path / "root"


def copy_export(exports: dict[str, Path], fmt: str, root: Path) -> Path:
    import shutil

    folder = root / "tt" / "case-v0"
    shutil.copytree(exports[fmt], folder)
    return folder / "data"


def edit_column(data: Path, fmt: str, column: str, change: Callable[[np.ndarray], None]) -> None:
    """Change one episode column of episode 0 in place, in the file Minari reads it from."""
    if fmt == "hdf5":
        with h5py.File(data / "main_data.hdf5", "r+") as f:
            values = f[f"episode_0/{column}"][()]
            change(values)
            f[f"episode_0/{column}"][...] = values
        return
    path = data / "0" / "part-0.arrow"
    with ipc.open_file(path) as reader:
        table = reader.read_all()
    i = table.schema.get_field_index(column)
    col = table.column(column).combine_chunks()
    if column == "observations":
        values = col.values.to_numpy().copy().reshape(len(col), -1)
        change(values)
        new = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), values.shape[1])
    else:
        values = col.to_numpy(zero_copy_only=False).copy()
        change(values)
        new = pa.array(values, type=col.type)
    table = table.set_column(i, table.schema.field(i), new)
    with ipc.new_file(path, table.schema) as writer:
        writer.write_table(table)


def edit_metadata(data: Path, change: Callable[[dict], None]) -> None:
    path = data / "metadata.json"
    meta = json.loads(path.read_text())
    change(meta)
    path.write_text(json.dumps(meta))


def _at(row: int, value: object) -> Callable[[np.ndarray], None]:
    def change(a: np.ndarray) -> None:
        a[row] = value

    return change


def _nudge(a: np.ndarray) -> None:
    a[5, 1] = a[5, 1] * 0.5  # still inside its range: only the checksum or the chain can tell


CHECKSUM = "do not match the checksum timbrel export stored"
EDITS: dict[str, tuple[str, Callable[[np.ndarray], None], str, str | None]] = {
    # edit: (column, change, what refuses it with the checksum, without it (None: nothing can tell))
    "a reward": ("rewards", _at(3, -2.0), CHECKSUM, "reward -2.0 where task mc2d-highpower gives -1.0"),
    # a state moved within its range, its neighbours' chain intact: only the dynamics could tell, and an
    # import from elsewhere is not held to them (docs/datasets.md); the same for push right -> push left
    "an observation": ("observations", _nudge, CHECKSUM, None),
    "an action": ("actions", _at(2, 0), CHECKSUM, None),
    "a flag": ("terminations", _at(10, True), CHECKSUM, "the episode ends before its last step"),
}


def _no_checksum(meta: dict) -> None:
    meta["timbrel"].pop("payload_sha256")


@pytest.mark.parametrize("checksum", [True, False], ids=["checksum", "checksum-removed"])
@pytest.mark.parametrize("edit", list(EDITS))
@pytest.mark.parametrize("fmt", ["hdf5", "arrow"])
def test_an_edited_export_is_refused_before_anything_is_written(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    root: Path,
    exports: dict[str, Path],
    fmt: str,
    edit: str,
    checksum: bool,
) -> None:
    data = copy_export(exports, fmt, root)
    column, change, with_checksum, without = EDITS[edit]
    edit_column(data, fmt, column, change)
    if not checksum:
        edit_metadata(data, _no_checksum)
    out = tmp_path / "out"
    args = ("import", "minari:tt/case-v0", "--root", root, "--out", out)
    words = with_checksum if checksum else without
    if words is None:
        assert cli.main([str(a) for a in args]) == 0  # what only a checksum catches
        return
    assert words in refused(capsys, *args, names="minari:tt/case-v0")
    assert not out.exists()


METADATA = {
    "mc3d with two variables": (
        lambda m: m["timbrel"]["task"].update(id="mc3d"),
        "the task contradicts itself: its id names built-in task mc3d",
    ),
    "another env spec": (
        lambda m: m.update(env_spec=m["env_spec"].replace("MountainCar2D-HighPower", "MountainCar3D")),
        "but its env spec is timbrel/MountainCar3D-v0",
    ),
    "counts that do not add up": (
        lambda m: m["timbrel"]["counts"].update(goals=1),
        "its timbrel metadata counts",
    ),
    "a seed that is a string": (
        lambda m: m["timbrel"]["sessions"][0].update(seed="0"),
        "sessions[0].seed is a string",
    ),
    "a task of wrong types": (
        lambda m: m["timbrel"]["task"].update(force="strong"),
        "task.force is a string",
    ),
    "a reversed range": (
        lambda m: m["timbrel"]["task"]["variables"][0].update(low=1.0),
        "has range [1.0, 0.6]",
    ),
}


@pytest.mark.parametrize("case", list(METADATA))
def test_metadata_that_contradicts_itself_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, root: Path, exports: dict[str, Path], case: str
) -> None:
    data = copy_export(exports, "hdf5", root)
    change, words = METADATA[case]
    edit_metadata(data, change)
    out = tmp_path / "out"
    err = refused(
        capsys, "import", "minari:tt/case-v0", "--root", root, "--out", out, names="minari:tt/case-v0"
    )
    assert words in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("fmt", "damage"),
    [
        ("hdf5", "zeros"),
        ("hdf5", "truncated"),
        ("arrow", "zeros"),
        ("arrow", "truncated"),
        ("arrow", "missing"),
        ("hdf5", "fifo"),
        ("arrow", "fifo"),
    ],
)
def test_a_damaged_minari_file_is_named(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    root: Path,
    exports: dict[str, Path],
    fmt: str,
    damage: str,
) -> None:
    data = copy_export(exports, fmt, root)
    path = data / "main_data.hdf5" if fmt == "hdf5" else data / "0" / "part-0.arrow"
    raw = path.read_bytes()
    if damage == "zeros":
        path.write_bytes(raw[:512] + bytes(len(raw) - 1024) + raw[-512:])
    elif damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "fifo":
        path.unlink()
        os.mkfifo(path)
    else:
        path.unlink()
    out = tmp_path / "out"
    refused(capsys, "import", "minari:tt/case-v0", "--root", root, "--out", out, names=data)
    assert not out.exists()


def test_import_refuses_a_folder_of_other_files(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, root: Path, exports: dict[str, Path]
) -> None:
    copy_export(exports, "hdf5", root)
    (tmp_path / "notes.txt").write_text("mine")
    args = ("import", "minari:tt/case-v0", "--root", root, "--out", tmp_path, "--overwrite")
    err = refused(capsys, *args, names=tmp_path)
    assert "holds no dataset but other files" in err


# --- recordings: the checksum beside a .rrd -----------------------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, datasets: dict[str, Path]) -> Path:
    out = tmp_path_factory.mktemp("rrd") / "run.rrd"
    assert cli.main(["replay", str(datasets["goal"]), "--out", str(out), "--quiet"]) == 0
    return out


def test_timbrel_writes_a_checksum_beside_each_recording(recording: Path) -> None:
    from pipeline.store.manifest import sha256

    side = recording.with_name("run.rrd.sha256")
    assert side.read_text() == f"{sha256(recording)}  run.rrd\n"
    assert cli.main(["replay", str(recording), "--summary"]) == 0


@pytest.mark.parametrize("where", [0.1, 0.3, 0.5, 0.7, 0.9, 0.99])
def test_a_recording_with_a_flipped_bit_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, recording: Path, where: float
) -> None:
    data = bytearray(recording.read_bytes())
    data[int(len(data) * where)] ^= 0x10
    cut = tmp_path / "run.rrd"
    cut.write_bytes(bytes(data))
    (tmp_path / "run.rrd.sha256").write_text(recording.with_name("run.rrd.sha256").read_text())
    err = refused(capsys, "replay", cut, "--summary", names=cut)
    assert "checksum mismatch with" in err and "run.rrd.sha256" in err
