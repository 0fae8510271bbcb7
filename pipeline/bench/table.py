"""`timbrel bench`: speed of our code next to a baseline measured in the same process.

Each benchmark module registers a function in `BENCHES` that returns rows;
every row puts our figure next to a baseline's and prints their ratio, so the
table is meaningful on any machine. Tests never assert wall times.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class BenchConfig:
    quick: bool = False
    """Tiny sizes, for the tests: checks that the benchmark runs, not how fast."""
    seed: int = 0
    """Seed of every run the benchmarks make."""
    progress: bool = True
    """Progress bars (of the benchmarks that run learners)."""


@dataclass(frozen=True)
class BenchRow:
    """One line of the table: our figure and the baseline's, in the same unit."""

    bench: str
    """Which benchmark (`store`, `agent`, ...)."""
    what: str
    """What was measured, e.g. `parquet write`."""
    ours: float
    """Our figure."""
    baseline: float
    """The baseline's figure, measured in the same run."""
    unit: str
    """Unit of both figures, e.g. `tuples/s` or `ms/step`."""
    baseline_name: str = ""
    """What the baseline is, e.g. `pyarrow.parquet.write_table`."""
    higher_is_better: bool = True
    """Throughputs: True; times: False."""
    note: str = ""
    """Goal or context, e.g. `goal >= 0.8`."""

    @property
    def ratio(self) -> float:
        """ours / baseline (throughputs) or baseline / ours (times): above 1 means ours is faster."""
        if self.higher_is_better:
            return self.ours / self.baseline if self.baseline else float("nan")
        return self.baseline / self.ours if self.ours else float("nan")


BenchFn = Callable[[BenchConfig], list[BenchRow]]
BENCHES: dict[str, BenchFn] = {}
"""Benchmarks by name; each module of this package registers its own."""

_MODULES: tuple[str, ...] = (
    "pipeline.bench.agent",
    "pipeline.bench.store",
    "pipeline.bench.transfer",
    "pipeline.bench.rerun",
)
"""Modules that register benchmarks, imported on demand (they pull in heavy dependencies)."""


def register_bench(name: str) -> Callable[[BenchFn], BenchFn]:
    def add(fn: BenchFn) -> BenchFn:
        BENCHES[name] = fn
        return fn

    return add


def load_benches() -> dict[str, BenchFn]:
    for module in _MODULES:
        importlib.import_module(module)
    return BENCHES


def _speed(ratio: float) -> str:
    """`1.23x`, or `n/a` where the ratio is undefined (a zero or unmeasurable figure)."""
    return f"{ratio:>6.2f}x" if math.isfinite(ratio) else f"{'n/a':>7}"


def format_table(rows: list[BenchRow]) -> str:
    header = (
        f"{'bench':<9} {'what':<34} {'ours':>14} {'baseline':>14} {'unit':<10} {'speed':>7}  baseline / note"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r.bench:<9} {r.what:<34} {r.ours:>14,.4g} {r.baseline:>14,.4g} {r.unit:<10} "
            f"{_speed(r.ratio)}  {r.baseline_name}{'; ' + r.note if r.note else ''}"
        )
    lines.append("speed: above 1.00x means ours is faster than the baseline measured in the same run.")
    return "\n".join(lines)


def main(names: list[str], cfg: BenchConfig) -> list[BenchRow]:
    benches = load_benches()
    unknown = [n for n in names if n not in benches]
    if unknown:
        raise ValueError(
            f"unknown benchmark {', '.join(unknown)}; choose from {', '.join(benches) or 'none'}"
        )
    rows: list[BenchRow] = []
    for name in names or list(benches):
        rows.extend(benches[name](cfg))
    print(format_table(rows))
    return rows
