"""The memory benchmark: a child process's own peak, and its `--quick` row."""

from __future__ import annotations

import numpy as np

from pipeline.bench.agent import _child, bench_memory
from pipeline.bench.table import BenchConfig


def test_a_child_reports_its_own_peak_not_its_parents() -> None:
    held = np.ones(50 * 2**20)  # 400 MiB resident here, in the parent, when the child starts
    code = "import json; from pipeline.bench.agent import peak_rss; print(json.dumps({'b': peak_rss()}))"
    child = _child(code)["b"]
    assert held.sum() > 0  # still held
    assert 0 < child < 0.75 * held.nbytes  # ru_maxrss would report at least the parent's 400 MiB


def test_quick_memory_bench_measures_a_small_trial() -> None:
    (row,) = bench_memory(BenchConfig(quick=True))
    assert row.bench == "memory" and row.unit == "GiB"
    assert row.ours > row.baseline > 0  # a trial holds more than the bare import
