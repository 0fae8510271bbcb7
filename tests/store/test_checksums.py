"""A file's SHA-256 is checked once per version and process; any change to the file means hashing again."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.store import STORAGES, DatasetError, checksums, open_dataset
from pipeline.store.checksums import FileStamp


@pytest.fixture
def settled(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Treat every file as settled (no racy window), and start with nothing remembered."""
    monkeypatch.setattr(checksums, "RACY_NS", 0)
    checksums.forget()
    yield
    checksums.forget()


def _no_hashing(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(path: Path) -> str:
        raise AssertionError(f"{path} was hashed")

    monkeypatch.setattr(checksums, "sha256", fail)


def _flip_a_byte(path: Path) -> None:
    time.sleep(0.05)  # past the file system's timestamp tick, as any real later change is
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("fmt", sorted(STORAGES))
def test_a_second_read_trusts_the_first_check_until_the_file_changes(
    copy: Callable[[str], Path], monkeypatch: pytest.MonkeyPatch, settled: None, fmt: str
) -> None:
    ds = copy("random2d")
    path = open_dataset(ds).file(fmt)
    first = open_dataset(ds).arrays(format=fmt)
    entry = open_dataset(ds).manifest.files[path.name]
    assert checksums.is_remembered(path, entry.sha256)
    with monkeypatch.context() as m:
        _no_hashing(m)
        assert open_dataset(ds).arrays(format=fmt).equals(first)
    _flip_a_byte(path)
    assert not checksums.is_remembered(path, entry.sha256)
    with pytest.raises(DatasetError, match=f"{path}: checksum mismatch"):
        open_dataset(ds).arrays(format=fmt)


def test_a_file_replaced_by_another_is_hashed_again(copy: Callable[[str], Path], settled: None) -> None:
    ds = copy("random2d")
    path = ds / "tuples.parquet"
    open_dataset(ds).arrays()
    stamp = FileStamp.of(path)
    other = ds / "other.parquet"
    data = bytearray(path.read_bytes())
    data[100] ^= 0x01
    other.write_bytes(bytes(data))
    os.utime(other, ns=(stamp.mtime_ns, stamp.mtime_ns))  # same size and mtime, another inode
    os.replace(other, path)
    with pytest.raises(DatasetError, match="checksum mismatch"):
        open_dataset(ds).arrays()


def test_a_file_changed_just_before_its_check_is_not_remembered(copy: Callable[[str], Path]) -> None:
    checksums.forget()
    ds = copy("random2d")
    (ds / "tuples.parquet").touch()  # changed now: within RACY_NS of the check below
    ds_open = open_dataset(ds)
    ds_open.arrays()
    sha = ds_open.manifest.files["tuples.parquet"].sha256
    assert not checksums.is_remembered(ds / "tuples.parquet", sha)


def test_verify_hashes_even_what_this_process_remembers(
    copy: Callable[[str], Path], capsys: pytest.CaptureFixture[str], settled: None
) -> None:
    """A change the stamp cannot show (as bit rot on the disk) is missed by reads, found by verify."""
    ds = copy("random2d")
    path = ds / "tuples.parquet"
    open_dataset(ds).arrays()
    sha = open_dataset(ds).manifest.files[path.name].sha256
    _flip_a_byte(path)
    checksums._VERIFIED[path.absolute()] = (FileStamp.of(path), sha)  # as if the stamp had not moved
    assert cli.main(["verify", str(ds)]) == 2
    assert f"{path}: checksum mismatch" in capsys.readouterr().err


def test_content_checks_are_remembered_with_the_checksum_and_redone_for_another_manifest(
    copy: Callable[[str], Path], monkeypatch: pytest.MonkeyPatch, settled: None
) -> None:
    from dataclasses import replace

    from pipeline.store import checks

    folder = copy("goal")
    ds = open_dataset(folder)
    ds.arrays()  # hashed and checked
    calls: list[object] = []
    with monkeypatch.context() as m:

        def spy(*a: object) -> tuple[str, None]:
            calls.append(a)
            return "", None

        m.setattr(checks, "tuples_problem", spy)
        assert open_dataset(folder).arrays().equals(ds.arrays())
        assert calls == []  # this file version already passed against this manifest
    relabeled = replace(ds, manifest=replace(ds.manifest, agent="random"))
    with pytest.raises(DatasetError, match="recorded by agent bang-bang"):
        relabeled.arrays()  # checked again: another manifest
