"""The sensitivity map from its finished trials: the transfer benefit per cell, as a CSV, heatmaps and
report.md.

Benefit = TIMBREL's mean steps per episode minus no transfer's, over
episodes 1-20 and 1-50 (negative: transfer saves steps), with Welch's p over
the per-trial means; beside it, how many trials of each condition ever reached
the goal and the baseline's median first-goal episode, so that a reader sees
how the baseline's speed and transfer's benefit relate.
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
from pipeline.analysis.report import ConditionResults, analyse, load_condition
from pipeline.experiments.paper import Experiment
from pipeline.experiments.sensitivity import BREADTHS, CELLS, THRESHOLDS, Cell
from pipeline.experiments.trials import Condition

MEASURES = (20, 50)
"""The early windows the map measures: mean steps over episodes 1-N."""


@dataclass(frozen=True)
class CellResult:
    """One cell's numbers."""

    cell: Cell
    plain: ConditionResults
    transfer: ConditionResults

    def early(self, r: ConditionResults, episodes: int) -> np.ndarray:
        """Per trial: mean steps over its first `episodes` episodes."""
        return np.nanmean(r.steps[:, :episodes], axis=1) if r.n else np.zeros(0)

    def benefit(self, episodes: int) -> tuple[float, float]:
        """(TIMBREL minus no transfer, Welch p) over episodes 1-`episodes`; NaN where not measurable."""
        a, b = self.early(self.transfer, episodes), self.early(self.plain, episodes)
        if len(a) < 2 or len(b) < 2:
            return float("nan"), float("nan")
        p = scipy.stats.ttest_ind(a, b, equal_var=False).pvalue
        return float(a.mean() - b.mean()), float(p)

    @staticmethod
    def first_goal(r: ConditionResults) -> float:
        """Median first-goal episode over the trials (a trial that never got there counts as infinite)."""
        return stats.median_first_goal(r.first_goals)


def write_csv(cells: list[CellResult], path: Path) -> None:
    header = ["cell", "threshold", "breadth", "trials_none", "trials_timbrel"]
    for n in MEASURES:
        header += [f"none_1_{n}", f"timbrel_1_{n}", f"benefit_1_{n}", f"p_1_{n}"]
    header += ["goal_trials_none", "goal_trials_timbrel", "first_goal_none", "first_goal_timbrel"]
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
        row += [sum(f is not None for f in r.first_goals) for r in (c.plain, c.transfer)]
        row += [stats.fmt(c.first_goal(c.plain), "g"), stats.fmt(c.first_goal(c.transfer), "g")]
        rows.append(row)
    with path.open("w", newline="") as f:
        csv.writer(f).writerows([header, *rows])


def _p(p: float) -> str:
    """A p-value for a reader: three decimals, or its order of magnitude below 0.001."""
    return "" if np.isnan(p) else (f"{p:.3f}" if p >= 0.001 else f"{p:.0e}")


def _annotation(c: CellResult, episodes: int) -> str:
    """A heatmap cell's text: the benefit and its p, the baseline's first goal, trials (if not all in)."""
    if not (c.plain.n and c.transfer.n):
        return f"not run yet\n{c.plain.n} + {c.transfer.n} trials"
    diff, p = c.benefit(episodes)
    base = c.first_goal(c.plain)
    goal = f"none in {c.plain.steps.shape[1]} ep." if np.isinf(base) else f"ep. {base:g}"
    return f"{diff:+.1f}\np {_p(p)}\nbase 1st goal:\n{goal}\nn = {c.plain.n} + {c.transfer.n}"


def _panel(ax: plt.Axes, cells: list[list[CellResult | None]], episodes: int, limit: float) -> object:
    """One heatmap panel: a cell per entry of `cells` (rows x columns), annotated; None: not run."""
    values = np.array([[np.nan if c is None else c.benefit(episodes)[0] for c in row] for row in cells])
    image = ax.imshow(values, cmap="RdYlGn_r", vmin=-limit, vmax=limit, aspect="auto")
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
    fig, axes = plt.subplots(
        1, 2, figsize=(8.5, 3.6), dpi=120, gridspec_kw={"width_ratios": [len(THRESHOLDS), len(off[0])]}
    )
    image = _panel(axes[0], grid, episodes, limit)
    _panel(axes[1], off, episodes, limit)
    axes[0].set_xticks(range(len(THRESHOLDS)), [f"{t:g}" for t in THRESHOLDS], fontsize=8)
    axes[0].set_yticks(range(len(BREADTHS)), [f"{b:g}" for b in BREADTHS], fontsize=8)
    axes[0].set_xlabel("exploration threshold")
    axes[0].set_ylabel("breadth b (8/9 grid)")
    axes[1].set_xticks(range(len(off[0])), [c.cell.name if c else "" for c in off[0]], fontsize=8)
    axes[1].set_yticks([])
    fig.colorbar(image, ax=axes, shrink=0.8, label="TIMBREL minus no transfer (steps)")  # type: ignore[arg-type]
    fig.suptitle(f"Transfer benefit: mean steps over episodes 1-{episodes} (negative: transfer helps)",
                 fontsize=9)  # fmt: skip
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def write_report(cells: list[CellResult], folder: Path, pngs: list[Path]) -> Path:
    lines = [
        "# Sensitivity: where TIMBREL pays",
        "",
        "Generated by `timbrel experiment sensitivity` from the trial tables in this folder "
        "(`sensitivity.csv` has every number). Benefit: TIMBREL's mean steps per episode minus no "
        "transfer's (negative: transfer helps); p: Welch's t-test over the per-trial means; goals: trials "
        "that ever reached the goal; base 1st goal: the no-transfer trials' median first-goal episode.",
        "",
        "| cell | trials, none + TIMBREL | base 1st goal | none, 1-20 | "
        + " | ".join(f"benefit 1-{n} (p)" for n in MEASURES)
        + " | reached the goal, none / TIMBREL |",
        "|---|---|---|---|" + "---|" * len(MEASURES) + "---|",
    ]
    for c in cells:
        benefits = [c.benefit(n) for n in MEASURES]
        goals = [sum(f is not None for f in r.first_goals) for r in (c.plain, c.transfer)]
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
