"""Claim metrics and report.md on synthetic trial results."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from pipeline.analysis.report import METRICS, ConditionResults, settings, write_report
from pipeline.experiments.paper import Claim, Experiment
from pipeline.experiments.trials import Condition


def _results(label: str, steps: np.ndarray, walls: float = 10.0) -> ConditionResults:
    goals = steps < 450
    firsts = tuple(int(np.argmax(g)) + 1 if g.any() else None for g in goals)
    cond = Condition(label=label, task="mc3d", agent="sarsa", episodes=steps.shape[1])
    n = steps.shape[0]
    return ConditionResults(
        cond, steps, tuple(bool(g[-1]) for g in goals), firsts, (walls,) * n, tuple(range(n))
    )


def _fixture() -> dict[str, ConditionResults]:
    rng = np.random.default_rng(0)
    base = np.full((12, 100), 500.0) - rng.uniform(0, 5, (12, 100))
    base[:, 60:] = 300 + rng.normal(0, 5, (12, 40))  # finds the goal at episode 61
    early = base.copy()
    early[:, :20] = 350 + rng.normal(0, 5, (12, 20))  # better for the first 2 points only
    early[:3, -1] = 500  # 3 trials end without the goal
    return {"base": _results("base", base), "early": _results("early", early, walls=21.0)}


def _measure(metric: str, labels: tuple[str, ...], paper: float) -> tuple[str, bool | None]:
    return METRICS[metric](Claim("c", metric, labels, paper), _fixture(), 10)


def test_metrics_measure_what_they_say() -> None:
    text, agrees = _measure("first_goal", ("base",), 50)
    assert text.startswith("median episode 61 (12/12") and agrees
    assert _measure("first_goal", ("base",), 10_000)[1] is False
    assert _measure("success", ("early",), 9 / 12) == ("9/12 trials", True)
    assert _measure("success", ("early",), 12 / 12)[1] is False
    text, agrees = _measure("better_points", ("early", "base"), 0.98)
    assert text.startswith("2/10 points") and "not at episodes 30" in text and agrees is False
    assert _measure("early_better", ("early", "base"), 2 / 5) == ("better at 2 of the first 5 points", True)
    assert _measure("early_only", ("early", "base"), 2 / 5)[1] is True
    # The other way round, the first condition is significantly worse at those 2 points: said so.
    assert _measure("early_only", ("base", "early"), 2 / 5) == (
        "better at 0 of the first 5 points, 0/5 later points; **worse** at 2/10 points",
        False,
    )
    assert _measure("better_points", ("base", "early"), 0.98)[0].endswith("; **worse** at 2/10 points")
    assert _measure("similar", ("early", "base"), 0.8)[0].startswith("no significant difference at")
    assert _measure("wall_ratio", ("early", "base"), 2.0) == ("2.10x (21 s vs 10 s per trial)", True)
    text, agrees = _measure("early_mean", ("early", "base"), 20)
    assert text.startswith("349.") and " vs 497.5 " in text and agrees is True
    assert _measure("early_mean", ("base", "early"), 20)[1] is False  # higher, however significant
    # Over episodes 1-60 the first 20 still differ, 21-60 do not: the means say so with a smaller gap.
    assert _measure("early_mean", ("early", "base"), 60)[0].startswith("448.")


def test_report_lists_claims_and_where_we_differ(tmp_path: Path) -> None:
    results = _fixture()
    exp = Experiment(
        name="x",
        title="X",
        conditions=tuple(r.condition for r in results.values()),
        baseline="base",
        claims=(
            Claim("early helps early", "early_better", ("early", "base"), 2 / 5),
            Claim("early wins everywhere", "better_points", ("early", "base"), 1.0),
        ),
    )
    text = write_report(exp, results, tmp_path, tmp_path / "curves.png").read_text()
    assert "| early helps early | 0.4 | better at 2 of the first 5 points | yes |" in text
    assert "| early wins everywhere | 1 | 2/10 points" in text and "| **no** |" in text
    assert "Where we differ from the paper:\n- early wins everywhere: the paper 1, ours 2/10 points" in text
    assert "| early | sarsa | mc3d | none | 12 | 100 |" in text
    # Each metric used says how it decides, once, as a list item (the docstring of its function).
    assert "How each verdict is decided:\n\n- `early_better`: Significantly better at the first 5" in text
    assert text.count("- `better_points`: ") == 1


def test_settings_name_the_options_every_fitted_rmax_condition_shares() -> None:
    own = (
        Condition(
            label="a", task="mc3d", agent="fitted-rmax", episodes=10, options={"transfer_guard": "none"}
        ),
        Condition(label="b", task="mc3d", agent="fitted-rmax", episodes=10),
        Condition(label="s", task="mc3d", agent="sarsa", episodes=10),
    )
    exp = Experiment(name="x", title="X", conditions=own, baseline="b", claims=())

    def run(**options: object) -> tuple[Condition, ...]:
        return tuple(
            dataclasses.replace(c, options={**c.options, **options}) if c.agent == "fitted-rmax" else c
            for c in own
        )

    assert settings(exp, own) == ""  # the paper's runs say nothing
    assert settings(exp, run(preset="original", threshold=4)) == " --set preset=original --set threshold=4"
    # A setting only some conditions have (as the sensitivity map's cells) is not the run's.
    differ = (dataclasses.replace(own[0], options={"preset": "original"}), own[1], own[2])
    assert settings(exp, differ) == ""
