"""The mapping study: one JSON file per pair and seed (skipped when done), and a report built from them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.analysis.mapping_report import write_report
from pipeline.experiments import mapping_study


def test_a_tiny_study_writes_its_seed_files_and_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(mapping_study, "SOURCE_EPISODES", 2)
    monkeypatch.setattr(mapping_study, "TARGET_EPISODES", (1, 2))
    pair = "mc2d-standard_to_mc2d-highpower"
    (done,) = mapping_study.run_study(tmp_path, seeds=1, pairs=[pair])
    record = json.loads(done.read_text())
    assert record["pair"] == pair and [r["target_episodes"] for r in record["rows"]] == [1, 2]
    assert record["rows"][0]["target_instances"] < record["rows"][1]["target_instances"]
    assert isinstance(record["rows"][0]["right"], bool)
    stamp = done.stat().st_mtime_ns
    mapping_study.run_study(tmp_path, seeds=1, pairs=[pair])  # done: not run again
    assert done.stat().st_mtime_ns == stamp
    report = write_report(tmp_path).read_text()
    assert f"| {pair} | 1 | 1 |" in report and f"| {pair} | 2 | 1 |" in report


def test_a_report_of_nothing_says_what_to_run(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="timbrel mapping study"):
        write_report(tmp_path)
