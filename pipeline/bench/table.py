"""`timbrel bench`: speed of our code next to a baseline measured in the same process.

Each benchmark module registers a function in `BENCHES` that returns rows;
every row puts our figure next to a baseline's and prints their ratio, so the
table is meaningful on any machine. Tests never assert wall times.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BenchConfig:
    quick: bool = False
    """Tiny sizes, for the tests: checks that the benchmark runs, not how fast."""
    seed: int = 0
    """Seed of every run the benchmarks make."""
    progress: bool = True
    """Progress bars (of the benchmarks that run learners)."""
    full: bool = False
    """Also the expensive rows (`transfer`: 12 seeds x 1000-episode trials, about an hour)."""


@dataclass(frozen=True)
class Spread:
    """A series of timings (per step, per episode, per repeat): what its median alone hides."""

    median: float
    mean: float
    total: float
    """The sum of the series, in seconds: what a user waits for (CPU or wall, as the row says)."""

    @classmethod
    def of(
        cls, values: Sequence[float] | np.ndarray, scale: float = 1.0, total: float | None = None
    ) -> Spread:
        """Median and mean of `values` times `scale` (e.g. 1000: seconds to ms); the total is the sum of
        `values` (seconds) unless given (when the values are rates, e.g. ms per step of each episode)."""
        v = np.asarray(values, dtype=np.float64)
        whole = float(v.sum()) if total is None else total
        if v.size == 0:
            return cls(math.nan, math.nan, whole)
        return cls(float(np.median(v)) * scale, float(v.mean()) * scale, whole)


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
    spread: Spread | None = None
    """Our series behind `ours` (then `ours` is one of its figures), if the row times one."""
    baseline_spread: Spread | None = None
    """The baseline's series, likewise."""

    @property
    def ratio(self) -> float:
        """ours / baseline (throughputs) or baseline / ours (times): above 1 means ours is faster."""
        if self.higher_is_better:
            return self.ours / self.baseline if self.baseline else float("nan")
        return self.baseline / self.ours if self.ours else float("nan")


BenchFn = Callable[[BenchConfig], list[BenchRow]]
BENCHES: dict[str, BenchFn] = {}
"""Benchmarks by name; each `bench_*` module registers its own."""

_MODULES: tuple[str, ...] = (
    "pipeline.bench.agent",
    "pipeline.bench.store",
    "pipeline.bench.transfer",
    "pipeline.bench.mapping",
    "pipeline.bench.rerun",
    "pipeline.bench.startup",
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


def _pair(ours: Spread | None, base: Spread | None, field: str, fmt: str) -> str:
    """`ours / baseline` of one Spread field, `-` where a side has no series."""
    sides = [format(getattr(s, field), fmt) if s is not None else "-" for s in (ours, base)]
    return "-" if sides == ["-", "-"] else " / ".join(sides)


def format_table(rows: list[BenchRow]) -> str:
    header = (
        f"{'bench':<9} {'what':<44} {'ours':>11} {'baseline':>11} {'unit':<12} {'speed':>7}  "
        f"{'median, ours / base':>21} {'mean, ours / base':>21} {'total s, ours / base':>21}  baseline / note"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        ours, base = r.spread, r.baseline_spread
        lines.append(
            f"{r.bench:<9} {r.what:<44} {r.ours:>11,.4g} {r.baseline:>11,.4g} {r.unit:<12} "
            f"{_speed(r.ratio)}  "
            f"{_pair(ours, base, 'median', '.4g'):>21} {_pair(ours, base, 'mean', '.4g'):>21} "
            f"{_pair(ours, base, 'total', ',.1f'):>21}  {r.baseline_name}{'; ' + r.note if r.note else ''}"
        )
    lines.append("speed: above 1.00x means ours is faster than the baseline measured in the same run.")
    lines.append("median, mean: of the row's series (per step, per episode or per repeat) in its unit;")
    lines.append("total s: the series' sum in seconds, what a user waits for; -: the row times no series.")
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
