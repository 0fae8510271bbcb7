"""`timbrel summarize`: results folders folded into one CSV row per transfer condition."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import scipy.stats

from pipeline.analysis.readings import summarize
from pipeline.experiments.paper import FIG5B
from pipeline.experiments.trials import TrialJob, TrialOutcome, finish
from tests.conftest import timbrel


def _fake_figure(folder: Path, means: tuple[float, ...], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Three finished 30-episode trials per Figure 5b condition (no transfer first), steps drawn at random."""
    written = {}
    for condition, mean in zip(FIG5B.conditions, means, strict=True):
        steps = np.minimum(rng.normal(mean, 25, (3, 30)).round(), 500).astype(int)
        for k, row in enumerate(steps):
            job = TrialJob(condition, k, k, folder / condition.slug, folder / "sources")
            job.folder.mkdir(parents=True, exist_ok=True)
            columns = {
                "episode": list(range(30)), "steps": row.tolist(), "return": (-row).tolist(),
                "success": (row < 500).tolist(), "seconds": [0.1] * 30,
            }  # fmt: skip
            finish(job, TrialOutcome(columns, 5.0, {}))
        written[condition.label] = steps
    return written


def test_each_transfer_condition_is_tested_against_its_own_baseline(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    a = _fake_figure(tmp_path / "probe-a", (450, 500, 420), rng)
    _fake_figure(tmp_path / "probe-b" / "fig5b", (470, 480, 400), rng)
    header, rows = summarize([tmp_path / "probe-a", tmp_path / "probe-b"], tmp_path)
    assert "goal_trials_none" in header
    labels = sorted(c.label for c in FIG5B.conditions[1:])
    want_rows = [("probe-a", x) for x in labels] + [("probe-b/fig5b", x) for x in labels]
    assert [(r[0], r[1]) for r in rows] == want_rows
    none, nogoal = a[FIG5B.conditions[0].label], a[FIG5B.conditions[1].label]
    row = next(r for r in rows if r[:2] == ["probe-a", FIG5B.conditions[1].label])
    assert abs(float(str(row[6])) - none[:, :20].mean()) < 0.051  # the CSV has one decimal
    assert abs(float(str(row[7])) - nogoal[:, :20].mean()) < 0.051
    p = scipy.stats.ttest_ind(nogoal[:, :20].mean(axis=1), none[:, :20].mean(axis=1), equal_var=False)
    assert np.isclose(float(str(row[8])), p.pvalue, rtol=1e-3)
    assert row[2] == 30 and row[3] == row[4] == 3


def test_the_command_extends_the_csv_and_keeps_other_folders_rows(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    _fake_figure(tmp_path / "probe-a", (450, 500, 420), rng)
    _fake_figure(tmp_path / "probe-b", (450, 500, 420), rng)
    out = tmp_path / "readings.csv"
    assert timbrel("summarize", str(tmp_path / "probe-a"), "--out", str(out)).returncode == 0
    assert timbrel("summarize", str(tmp_path / "probe-b"), "--out", str(out)).returncode == 0
    again = timbrel("summarize", str(tmp_path / "probe-b"), "--out", str(out))
    assert again.returncode == 0 and "2 rows" in again.stdout
    rows = list(csv.DictReader(out.open()))
    assert [r["folder"] for r in rows] == ["probe-a", "probe-a", "probe-b", "probe-b"]
    assert all(r["trials"] == "3" and r["episodes"] == "30" for r in rows)


def test_bad_folders_are_one_line_errors(tmp_path: Path) -> None:
    missing = timbrel("summarize", str(tmp_path / "nope"), "--out", str(tmp_path / "r.csv"))
    assert missing.returncode == 2 and "nope: no such results folder" in missing.stderr
    empty = timbrel("summarize", str(tmp_path), "--out", str(tmp_path / "r.csv"))
    assert empty.returncode == 2 and "no transfer condition with finished trials" in empty.stderr
    elsewhere = timbrel("summarize", str(tmp_path), "--out", str(tmp_path / "sub" / "r.csv"))
    assert elsewhere.returncode == 2 and "pass --root" in elsewhere.stderr
    assert "Traceback" not in missing.stderr + empty.stderr + elsewhere.stderr
