"""The sensitivity map: its numbers from synthetic trials, and the command end to end on a tiny budget."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import scipy.stats

from pipeline.analysis.report import ConditionResults, load_condition
from pipeline.analysis.sensitivity import CellResult, analyse_sensitivity
from pipeline.experiments.sensitivity import CELLS, SENSITIVITY
from pipeline.experiments.trials import TrialJob, TrialOutcome, finish
from tests.conftest import timbrel


def _results(steps: np.ndarray, firsts: tuple[int | None, ...]) -> ConditionResults:
    plain = CELLS[0].conditions()[0]
    n = len(steps)
    return ConditionResults(plain, steps, (True,) * n, firsts, (1.0,) * n, tuple(range(n)))


def test_benefit_is_transfer_minus_none_with_welch_p_over_trial_means() -> None:
    rng = np.random.default_rng(0)
    none = rng.normal(450, 20, (12, 50))
    transfer = rng.normal(420, 20, (12, 50))
    cell = CellResult(CELLS[0], _results(none, (9,) * 11 + (None,)), _results(transfer, (5,) * 12))
    diff, p = cell.benefit(20)
    assert np.isclose(diff, transfer[:, :20].mean() - none[:, :20].mean()) and diff < 0
    want = scipy.stats.ttest_ind(transfer[:, :20].mean(axis=1), none[:, :20].mean(axis=1), equal_var=False)
    assert np.isclose(p, want.pvalue)
    assert CellResult.first_goal(cell.plain) == 9 and CellResult.first_goal(cell.transfer) == 5
    never = _results(none[:3], (None, None, 4))
    assert np.isinf(CellResult.first_goal(never))  # the median of (4, inf, inf)


def test_the_map_has_the_issues_cells() -> None:
    on_grid = {(c.threshold, c.breadth) for c in CELLS if c.threshold is not None}
    assert on_grid == {(t, b) for t in (1.0, 2.0, 4.0, 8.0) for b in (0.2, 0.4)}
    assert any(c.options == {"preset": "original"} for c in CELLS) and len(CELLS) >= 9
    assert SENSITIVITY.trials == 12 and {c.episodes for c in SENSITIVITY.conditions} == {50}


def _fake_trials(folder: Path, trials: int, rng: np.random.Generator) -> None:
    """Finished trials for every condition, written by the runner's own `finish` (steps drawn at random)."""
    for cell in CELLS:
        for condition, mean in zip(cell.conditions(), (450, 430), strict=True):
            for k in range(trials):
                job = TrialJob(condition, k, k, folder / condition.slug, folder / "sources")
                job.folder.mkdir(parents=True, exist_ok=True)
                steps = np.minimum(rng.normal(mean, 30, 50).round(), 500).astype(int).tolist()
                columns = {
                    "episode": list(range(50)), "steps": steps, "return": [-s for s in steps],
                    "success": [s < 500 for s in steps], "seconds": [0.1] * 50,
                }  # fmt: skip
                finish(job, TrialOutcome(columns, 5.0, {}))


def test_analysis_writes_the_csv_heatmaps_and_report_from_trial_files(tmp_path: Path) -> None:
    _fake_trials(tmp_path, 3, np.random.default_rng(1))
    report = analyse_sensitivity(SENSITIVITY, tmp_path, SENSITIVITY.conditions, 3)
    rows = list(csv.DictReader((tmp_path / "sensitivity.csv").open()))
    assert [r["cell"] for r in rows] == [c.name for c in CELLS]
    first = CellResult(
        CELLS[0], *(load_condition(c, tmp_path / c.slug, 3) for c in CELLS[0].conditions())
    )  # fmt: skip
    diff, p = first.benefit(20)
    assert rows[0]["benefit_1_20"] == f"{diff:.1f}" and rows[0]["p_1_20"] == f"{p:.4f}"
    assert all(r["trials_none"] == r["trials_timbrel"] == "3" for r in rows)
    for n in (20, 50):
        assert (tmp_path / f"sensitivity-1-{n}.png").stat().st_size > 10_000
    text = report.read_text()
    assert all(c.name in text for c in CELLS) and "sensitivity-1-20.png" in text


def test_sensitivity_command_runs_and_documents_itself(tmp_path: Path) -> None:
    helped = timbrel("experiment", "--help")
    assert "sensitivity" in helped.stdout and "sensitivity.csv" in helped.stdout
    coarse = ("--set", "grid_points=3")
    only = ("--only", CELLS[0].conditions()[0].label)  # no source to record: a quick run of the wiring
    args = ("sensitivity", "--trials", "2", "--episodes", "2", "--workers", "1", "--out", str(tmp_path))
    out = timbrel("experiment", *args, *coarse, *only)
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader((tmp_path / "sensitivity" / "sensitivity.csv").open()))
    assert [(r["trials_none"], r["trials_timbrel"]) for r in rows[:2]] == [("2", "0"), ("0", "0")]
    assert (tmp_path / "sensitivity" / "sensitivity-1-20.png").exists()
