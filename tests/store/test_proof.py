"""Repair keeps the copy whose content proves the most, a failed command leaves the dataset as it was,
and a refused one creates nothing."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline import cli
from pipeline.store import STORAGES, DatasetWriter, RunInfo, open_dataset
from pipeline.store.manifest import read_manifest, sha256
from pipeline.store.verify import verify

from .conftest import valid_tuples
from .test_bad_input import fails
from .test_trust import edit_manifest


def snapshot(folder: Path) -> dict[str, str]:
    """Every file of the folder by name, with its SHA-256."""
    return {p.name: sha256(p) for p in sorted(folder.iterdir()) if p.is_file()}


def as_an_interrupted_import_leaves_it(folder: Path, cut: float = 0.5) -> None:
    """The state `import` left when killed while writing its second format: a finished Parquet file, the
    first `cut` of the MCAP file as `tuples.mcap.tmp`, and a manifest with `complete: false` and no files."""
    mcap = folder / "tuples.mcap"
    data = mcap.read_bytes()
    (folder / "tuples.mcap.tmp").write_bytes(data[: int(len(data) * cut)])
    mcap.unlink()
    edit_manifest(folder, lambda d: d.update(complete=False, files={}))


def test_a_finished_file_the_manifest_does_not_list_beats_a_half_written_tmp(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("goal")
    good = open_dataset(ds).arrays()
    as_an_interrupted_import_leaves_it(ds)
    assert len(STORAGES["mcap"].recover(ds / "tuples.mcap.tmp", read_manifest(ds).task).episode) < len(good)
    assert cli.main(["verify", "--repair", str(ds)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "kept 3 episodes from parquet tuples.parquet" in out
    assert "dropped mcap tuples.mcap.tmp" in out and "fewer finished episodes" in out
    assert all(open_dataset(ds).arrays(format=f).equals(good) for f in STORAGES)
    assert sorted(p.name for p in ds.iterdir()) == ["manifest.json", "tuples.mcap", "tuples.parquet"]


def strip_metadata(parquet: Path, into: Path) -> None:
    """`parquet` written to `into` without any timbrel metadata (it can no longer say what it holds)."""
    table = pq.read_table(parquet)
    pq.write_table(table.replace_schema_metadata(None), into)


def test_a_copy_of_another_task_without_its_metadata_is_never_relabelled(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    """The issue's case: mc2d-highpower tuples, metadata stripped, in an mc2d-standard folder (MCAP
    removed). Every check of mc2d-standard passes, but its dynamics do not."""
    highpower, standard = copy("goal"), copy("random2d")
    strip_metadata(highpower / "tuples.parquet", standard / "tuples.parquet")
    (standard / "tuples.mcap").unlink()
    before = snapshot(standard)
    err = fails(capsys, "verify", "--repair", standard)
    assert f"{standard}: cannot repair" in err and "tuples.parquet" in err
    assert "no timbrel metadata" in err and "task mc2d-standard's dynamics" in err
    assert snapshot(standard) == before


def test_a_copy_without_its_metadata_that_the_dynamics_confirm_is_kept(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    good = open_dataset(ds).arrays()
    strip_metadata(ds / "tuples.parquet", ds / "tuples.parquet")
    (ds / "tuples.mcap").unlink()
    assert cli.main(["verify", "--repair", str(ds)]) == 0, capsys.readouterr().err
    assert "proved by task mc2d-standard's dynamics" in capsys.readouterr().out
    assert all(open_dataset(ds).arrays(format=f).equals(good) for f in STORAGES)


def test_a_copy_without_metadata_of_a_task_whose_dynamics_are_unknown_is_refused(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    strip_metadata(ds / "tuples.parquet", ds / "tuples.parquet")
    (ds / "tuples.mcap").unlink()
    edit_manifest(ds, lambda d: d["task"].update(id="my-car", gym_id="mine/MyCar-v0"))
    err = fails(capsys, "verify", "--repair", ds)
    assert "no timbrel metadata" in err and "dynamics of task my-car are unknown" in err


def test_a_journal_with_more_episodes_beats_the_unlisted_final_files_of_a_killed_append(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    """`record --append` killed after an episode: the old final files (no longer listed) hold two episodes,
    the journals three."""
    ds = copy("random2d")
    task = read_manifest(ds).task
    w = DatasetWriter(ds, RunInfo(task, "random", {}, 9), mode="append")
    w.write_episodes(valid_tuples(task, 1, 30, seed=4))
    for fw in w.writers:
        fw.abort()  # as a kill leaves them: the journals, no final file
    w._lock.release()
    assert cli.main(["verify", "--repair", str(ds)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "kept 3 episodes from parquet tuples.parquet.journal" in out
    assert "dropped" in out and "fewer finished episodes" in out
    assert open_dataset(ds).manifest.episodes == 3 and all(c.ok for c in verify(ds))


# --- a failed command never makes a dataset worse ----------------------------------------------


@contextmanager
def immutable(path: Path) -> Iterator[None]:
    """`chattr +i path` for the block (skips the test where the file system or user cannot)."""
    if shutil.which("chattr") is None:
        pytest.skip("no chattr")
    if subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode != 0:
        pytest.skip("cannot make a file immutable here")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


def in_the_way(folder: Path, name: str) -> None:
    """A folder (holding a file) where a command writes `name`."""
    (folder / name).mkdir()
    (folder / name / "mine.txt").write_text("mine")


def no_tmp_left(folder: Path, before: dict[str, str]) -> None:
    assert snapshot(folder) == before
    assert not [p.name for p in folder.iterdir() if p.name.endswith((".tmp", ".journal", ".old"))]


@pytest.mark.parametrize("fmt", sorted(STORAGES))
def test_a_convert_that_cannot_write_leaves_the_dataset_as_it_was(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], fmt: str
) -> None:
    ds = copy("goal")
    target = ds / STORAGES[fmt].filename
    before = snapshot(ds)
    with immutable(target):
        err = fails(capsys, "convert", ds, "--to", fmt)
        assert str(target) in err
        no_tmp_left(ds, before)
    assert all(c.ok for c in verify(ds))


@pytest.mark.parametrize("fmt", sorted(STORAGES))
def test_a_convert_with_a_folder_in_the_way_leaves_the_dataset_as_it_was(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], fmt: str
) -> None:
    ds = copy("goal")
    in_the_way(ds, STORAGES[fmt].filename + ".tmp")
    before = snapshot(ds)
    err = fails(capsys, "convert", ds, "--to", fmt)
    assert STORAGES[fmt].filename + ".tmp" in err
    assert snapshot(ds) == before and (ds / (STORAGES[fmt].filename + ".tmp") / "mine.txt").is_file()
    assert all(c.ok for c in verify(ds))


def test_a_repair_that_cannot_write_leaves_the_dataset_as_it_was(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("goal")
    mcap = ds / "tuples.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-200])  # damaged: repair rewrites it from Parquet
    before = snapshot(ds)
    with immutable(mcap):
        err = fails(capsys, "verify", "--repair", ds)
        assert str(mcap) in err
        no_tmp_left(ds, before)
    assert read_manifest(ds).complete


def test_an_append_that_cannot_write_leaves_the_dataset_as_it_was(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    in_the_way(ds, "tuples.mcap.journal")
    before = snapshot(ds)
    err = fails(capsys, "record", "--episodes", "1", "--seed", "5", "--append", "--quiet", "--out", ds)
    assert "tuples.mcap.journal" in err
    assert snapshot(ds) == before
    assert all(c.ok for c in verify(ds))


def test_an_import_overwrite_that_cannot_write_leaves_the_dataset_as_it_was(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], tmp_path: Path
) -> None:
    pytest.importorskip("minari")
    ds = copy("random2d")
    root = tmp_path / "minari-root"
    export = ["export", str(copy("goal")), "--to", "minari", "--name", "tests/goal-v0", "--root", str(root)]
    assert cli.main(export) == 0
    in_the_way(ds, "tuples.mcap.tmp")
    before = snapshot(ds)
    err = fails(capsys, "import", "minari:tests/goal-v0", "--root", root, "--out", ds, "--overwrite")
    assert "tuples.mcap.tmp" in err
    assert snapshot(ds) == before
    assert all(c.ok for c in verify(ds))


# --- a refused command creates nothing ---------------------------------------------------------


def test_a_record_that_cannot_write_creates_no_folder(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pipeline.store.formats import mcap

    def cannot(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied", "tuples.mcap.journal")

    monkeypatch.setattr(mcap.McapJournalWriter, "__init__", cannot)
    out = tmp_path / "new" / "ds"
    fails(capsys, "record", "--episodes", "1", "--quiet", "--out", out)
    assert not (tmp_path / "new").exists()


def test_a_failed_minari_lookup_creates_no_minari_root(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("minari")
    root = tmp_path / "home" / ".minari-root"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    assert "no Minari dataset" in fails(capsys, "import", "minari:tests/none-v0", "--out", tmp_path / "ds")
    assert not root.exists() and not (tmp_path / "ds").exists()
    monkeypatch.delenv("MINARI_DATASETS_PATH")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert "no Minari dataset" in fails(capsys, "import", "minari:tests/none-v0", "--out", tmp_path / "ds")
    assert not (tmp_path / "home" / ".minari").exists() and not (tmp_path / "ds").exists()


def test_an_import_that_cannot_write_creates_no_folder(
    capsys: pytest.CaptureFixture[str],
    copy: Callable[[str], Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("minari")
    from pipeline.store.formats import mcap

    root = tmp_path / "minari-root"
    export = ["export", str(copy("goal")), "--to", "minari", "--name", "tests/goal-v0", "--root", str(root)]
    assert cli.main(export) == 0

    def cannot(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied", "tuples.mcap.tmp")

    monkeypatch.setattr(mcap.McapJournalWriter, "__init__", cannot)
    out = tmp_path / "new" / "ds"
    assert "tuples.mcap.tmp" in fails(capsys, "import", "minari:tests/goal-v0", "--root", root, "--out", out)
    assert not (tmp_path / "new").exists()


def test_an_export_that_cannot_write_creates_no_minari_root(
    capsys: pytest.CaptureFixture[str],
    copy: Callable[[str], Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("minari")
    from pipeline.store.minari import exporting

    def full(data: Path, *args: object) -> None:
        raise OSError(28, "No space left on device", str(data))

    monkeypatch.setattr(exporting, "_write", full)
    root = tmp_path / "new" / "minari-root"
    err = fails(capsys, "export", copy("goal"), "--to", "minari", "--name", "tests/goal-v0", "--root", root)
    assert "cannot write the Minari dataset" in err
    assert not (tmp_path / "new").exists()
