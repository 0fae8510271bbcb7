"""The sample datasets under datasets/samples/ are real: each passes `timbrel verify`, in both formats.

They were made by `timbrel record` (datasets/README.md has the command); a
change of the dataset schema that stops one from verifying must re-record it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import timbrel

HERE = Path(__file__).resolve().parents[1] / "datasets" / "samples"
SAMPLES = sorted(p for p in HERE.iterdir() if p.is_dir()) if HERE.is_dir() else []
LIMIT = 300_000
"""Bytes a sample may take: small enough for the repository."""


def test_there_are_samples() -> None:
    assert SAMPLES, "datasets/samples/ holds no sample dataset (datasets/README.md promises one)"


@pytest.mark.parametrize("sample", SAMPLES, ids=[p.name for p in SAMPLES])
def test_sample_verifies_in_both_formats(sample: Path) -> None:
    assert {p.name for p in sample.iterdir()} >= {"manifest.json", "tuples.parquet", "tuples.mcap"}
    assert sum(p.stat().st_size for p in sample.iterdir()) <= LIMIT
    done = timbrel("verify", sample)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "parquet and mcap hold identical tuples" in done.stdout
