"""The bench table: medians, means and totals beside each row's figure; the CLI start-up rows."""

from __future__ import annotations

import math

from pipeline.bench.startup import startup_rows
from pipeline.bench.table import BenchRow, Spread, format_table


def test_a_spread_keeps_what_the_median_hides() -> None:
    s = Spread.of([0.001, 0.001, 0.010], scale=1000.0)
    assert math.isclose(s.median, 1.0) and math.isclose(s.mean, 4.0) and math.isclose(s.total, 0.012)
    rates = Spread.of([2.0, 4.0], total=30.0)  # rates (ms per step of each episode): the total is given
    assert (rates.median, rates.mean, rates.total) == (3.0, 3.0, 30.0)
    assert math.isnan(Spread.of([]).median) and Spread.of([]).total == 0.0


def test_the_table_prints_both_sides_spreads_and_a_dash_without_one() -> None:
    ours, base = Spread.of([0.001, 0.003], 1000.0), Spread.of([0.004], 1000.0)
    rows = [
        BenchRow("agent", "timed", 2.0, 4.0, "ms/step", "naive", False, "", ours, base),
        BenchRow("agent", "against a constant", 2.0, 0.334, "ms/step", "C++", False, "", ours),
        BenchRow("store", "one figure", 5.0, 4.0, "tuples/s"),
    ]
    timed, constant, single = format_table(rows).splitlines()[2:5]
    assert "2 / 4" in timed and "0.0 / 0.0" in timed  # medians; totals in seconds
    assert "2 / -" in constant
    assert " - " in single and "/" not in single.split("tuples/s")[1].split(";")[0]


def test_startup_rows_time_the_cli_against_bare_python() -> None:
    rows = startup_rows(repeats=1)
    assert [r.what for r in rows] == ["start-up, timbrel --version", "start-up, timbrel --help"]
    for r in rows:
        assert r.baseline_name == "python -c pass" and r.ours > r.baseline > 0
        assert r.spread is not None and r.baseline_spread is not None
