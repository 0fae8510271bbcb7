"""The sensitivity map from its finished trials: the transfer benefit per cell, as a CSV, heatmaps and
report.md.

Benefit = TIMBREL's mean steps per episode minus no transfer's, over
episodes 1-20 and 1-50 (negative: transfer saves steps), with Welch's p over
the per-trial means; beside it, how many trials of each condition ever reached
the goal and the baseline's median first-goal episode, so that a reader sees
how the baseline's speed and transfer's benefit relate. (On a task measured by
its return, `measure.py`, the same files speak of return, a positive benefit
being transfer's help, and of success.)
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import scipy.stats

from pipeline.analysis import stats
from pipeline.analysis.measure import STEPS, Measure, common
from pipeline.analysis.report import ConditionResults, analyse, load_condition
from pipeline.experiments.paper import Experiment
from pipeline.experiments.sensitivity import BREADTHS, CELLS, THRESHOLDS, Cell
from pipeline.experiments.trials import Condition

MEASURES = (20, 50)
"""The early windows the map measures: the mean measure (steps) over episodes 1-N."""


@dataclass(frozen=True)
class CellResult:
    """One cell's numbers."""

    cell: Cell
    plain: ConditionResults
    transfer: ConditionResults

    @property
    def measure(self) -> Measure:
        return common([self.plain.measure, self.transfer.measure], self.cell.name)

    def early(self, r: ConditionResults, episodes: int) -> np.ndarray:
        """Per trial: its mean measure over its first `episodes` episodes."""
        return np.nanmean(r.values[:, :episodes], axis=1) if r.n else np.zeros(0)

    def benefit(self, episodes: int) -> tuple[float, float]:
        """(TIMBREL minus no transfer, Welch p) over episodes 1-`episodes`; NaN where not measurable."""
        a, b = self.early(self.transfer, episodes), self.early(self.plain, episodes)
        if len(a) < 2 or len(b) < 2:
            return float("nan"), float("nan")
        p = scipy.stats.ttest_ind(a, b, equal_var=False).pvalue
        return float(a.mean() - b.mean()), float(p)

    @staticmethod
    def first_goal(r: ConditionResults) -> float:
        """Median first successful episode over the trials (one that never succeeded counts as infinite)."""
        return stats.median_first_success(r.first_successes)


def _measure(cells: list[CellResult]) -> Measure:
    return common([c.measure for c in cells], "the sensitivity map") if cells else STEPS


def write_csv(cells: list[CellResult], path: Path) -> None:
    header = ["cell", "threshold", "breadth", "trials_none", "trials_timbrel"]
    for n in MEASURES:
        header += [f"none_1_{n}", f"timbrel_1_{n}", f"benefit_1_{n}", f"p_1_{n}"]
    won = "goal" if _measure(cells).goal else "success"
    header += [f"{won}_trials_none", f"{won}_trials_timbrel", f"first_{won}_none", f"first_{won}_timbrel"]
    rows = []
    for c in cells:
        row: list[object] = [
            c.cell.name,
            c.cell.threshold or "",
            c.cell.breadth or "",
            c.plain.n,
            c.transfer.n,
        ]
        for n in MEASURES:
            diff, p = c.benefit(n)
            means = [c.early(r, n).mean() if r.n else float("nan") for r in (c.plain, c.transfer)]
            row += [stats.fmt(means[0]), stats.fmt(means[1]), stats.fmt(diff), stats.fmt(p, ".4f")]
        row += [sum(f is not None for f in r.first_successes) for r in (c.plain, c.transfer)]
        row += [stats.fmt(c.first_goal(c.plain), "g"), stats.fmt(c.first_goal(c.transfer), "g")]
        rows.append(row)
    with path.open("w", newline="") as f:
        csv.writer(f).writerows([header, *rows])


def _p(p: float) -> str:
    """A p-value for a reader: three decimals, or its order of magnitude below 0.001."""
    return "" if np.isnan(p) else (f"{p:.3f}" if p >= 0.001 else f"{p:.0e}")


def _annotation(c: CellResult, episodes: int) -> str:
    """A heatmap cell's text: the benefit and its p, the baseline's first success, trials (if not all in)."""
    if not (c.plain.n and c.transfer.n):
        return f"not run yet\n{c.plain.n} + {c.transfer.n} trials"
    diff, p = c.benefit(episodes)
    base = c.first_goal(c.plain)
    goal = f"none in {c.plain.values.shape[1]} ep." if np.isinf(base) else f"ep. {base:g}"
    first = "1st goal" if c.measure.goal else "1st success"
    return f"{diff:+.1f}\np {_p(p)}\nbase {first}:\n{goal}\nn = {c.plain.n} + {c.transfer.n}"


def _panel(
    ax: plt.Axes, cells: list[list[CellResult | None]], episodes: int, limit: float, m: Measure
) -> object:
    """One heatmap panel: a cell per entry of `cells` (rows x columns), annotated; None: not run.
    Green is where transfer helps (fewer steps, or a higher return)."""
    values = np.array([[np.nan if c is None else c.benefit(episodes)[0] for c in row] for row in cells])
    cmap = "RdYlGn_r" if m.lower_is_better else "RdYlGn"
    image = ax.imshow(values, cmap=cmap, vmin=-limit, vmax=limit, aspect="auto")
    for (i, j), c in np.ndenumerate(np.array(cells, dtype=object)):
        if c is not None:
            ax.text(j, i, _annotation(c, episodes), ha="center", va="center", fontsize=7)
    return image


def plot_measure(cells: list[CellResult], episodes: int, path: Path) -> Path:
    """Heatmap of the benefit over episodes 1-`episodes`: breadth x threshold, and the off-grid cells."""
    on_grid = {(c.cell.breadth, c.cell.threshold): c for c in cells if c.cell.threshold is not None}
    grid = [[on_grid.get((b, t)) for t in THRESHOLDS] for b in BREADTHS]
    off: list[list[CellResult | None]] = [[c for c in cells if c.cell.threshold is None] or [None]]
    finite = [abs(c.benefit(episodes)[0]) for c in cells if np.isfinite(c.benefit(episodes)[0])]
    limit = max([1.0, *finite])
    m = _measure(cells)
    fig, axes = plt.subplots(
        1, 2, figsize=(8.5, 3.6), dpi=120, gridspec_kw={"width_ratios": [len(THRESHOLDS), len(off[0])]}
    )
    image = _panel(axes[0], grid, episodes, limit, m)
    _panel(axes[1], off, episodes, limit, m)
    axes[0].set_xticks(range(len(THRESHOLDS)), [f"{t:g}" for t in THRESHOLDS], fontsize=8)
    axes[0].set_yticks(range(len(BREADTHS)), [f"{b:g}" for b in BREADTHS], fontsize=8)
    axes[0].set_xlabel("exploration threshold")
    axes[0].set_ylabel("breadth b (8/9 grid)")
    axes[1].set_xticks(range(len(off[0])), [c.cell.name if c else "" for c in off[0]], fontsize=8)
    axes[1].set_yticks([])
    label = f"TIMBREL minus no transfer ({m.name})"
    fig.colorbar(image, ax=axes, shrink=0.8, label=label)  # type: ignore[arg-type]
    helps = "negative" if m.lower_is_better else "positive"
    fig.suptitle(f"Transfer benefit: mean {m.name} over episodes 1-{episodes} ({helps}: transfer helps)",
                 fontsize=9)  # fmt: skip
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def _legend(m: Measure) -> tuple[str, str, str]:
    """The report's explanation of its columns, and the headers of its first-success and success columns."""
    if m == STEPS:
        return (
            "Benefit: TIMBREL's mean steps per episode minus no transfer's (negative: transfer helps); p: "
            "Welch's t-test over the per-trial means; goals: trials that ever reached the goal; base 1st "
            "goal: the no-transfer trials' median first-goal episode.",
            "base 1st goal",
            "reached the goal, none / TIMBREL",
        )
    helps = "negative" if m.lower_is_better else "positive"
    return (
        f"Benefit: TIMBREL's mean {m.per_episode} minus no transfer's ({helps}: transfer helps); p: "
        f"Welch's t-test over the per-trial means; an episode succeeds when {m.rule}; base 1st success: the "
        "no-transfer trials' median first successful episode.",
        "base 1st success",
        "ever succeeded, none / TIMBREL",
    )


def write_report(cells: list[CellResult], folder: Path, pngs: list[Path]) -> Path:
    legend, first_header, success_header = _legend(_measure(cells))
    lines = [
        "# Sensitivity: where TIMBREL pays",
        "",
        "Generated by `timbrel experiment sensitivity` from the trial tables in this folder "
        f"(`sensitivity.csv` has every number). {legend}",
        "",
        f"| cell | trials, none + TIMBREL | {first_header} | none, 1-20 | "
        + " | ".join(f"benefit 1-{n} (p)" for n in MEASURES)
        + f" | {success_header} |",
        "|---|---|---|---|" + "---|" * len(MEASURES) + "---|",
    ]
    for c in cells:
        benefits = [c.benefit(n) for n in MEASURES]
        goals = [sum(f is not None for f in r.first_successes) for r in (c.plain, c.transfer)]
        base = c.early(c.plain, MEASURES[0]).mean() if c.plain.n else float("nan")
        first = stats.fmt(c.first_goal(c.plain), "g")
        lines.append(
            f"| {c.cell.name} | {c.plain.n} + {c.transfer.n} | {first} | {stats.fmt(base)} | "
            + " | ".join(f"{d:+.1f} ({_p(p)})" if np.isfinite(d) else "not run" for d, p in benefits)
            + f" | {goals[0]}/{c.plain.n} / {goals[1]}/{c.transfer.n} |"
        )
    lines += ["", *(f"![{p.stem}]({p.name})" for p in pngs), ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


def analyse_sensitivity(
    exp: Experiment, folder: Path, conditions: tuple[Condition, ...], trials: int
) -> Path:
    """The figure outputs (curves, t-tests, success, wall times), then the map's CSV, heatmaps and report."""
    analyse(exp, folder, conditions, trials)
    by_label = {c.label: c for c in conditions}
    cells = []
    for cell in CELLS:
        plain, transfer = (by_label[c.label] for c in cell.conditions())
        cells.append(
            CellResult(
                cell,
                load_condition(plain, folder / plain.slug, trials),
                load_condition(transfer, folder / transfer.slug, trials),
            )
        )
    write_csv(cells, folder / "sensitivity.csv")
    pngs = [plot_measure(cells, n, folder / f"sensitivity-1-{n}.png") for n in MEASURES]
    return write_report(cells, folder, pngs)
