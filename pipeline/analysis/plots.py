"""Learning curves in the paper's style: the task's measure per episode (steps, or return), mean with
standard-error bands."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from pipeline.analysis import stats
from pipeline.analysis.measure import STEPS, Measure


def plot_curves(
    curves: Mapping[str, np.ndarray],
    path: Path,
    title: str,
    window: int = 10,
    log_x: bool = False,
    measure: Measure = STEPS,
) -> Path:
    """Plot each (trials, episodes) curve set smoothed over `window` episodes, mean +- standard error;
    `measure` names the y axis (steps start at 0; a return may be below it)."""
    fig, ax = plt.subplots(figsize=(7.0, 4.5), dpi=120)
    for label, values in curves.items():
        if values.size == 0:
            continue
        points = stats.smooth(values, window)
        mean, sem = stats.mean_sem(points)
        x = stats.block_episodes(values.shape[1], window)
        trials = f"{values.shape[0]} trial{'s' if values.shape[0] != 1 else ''}"
        line = ax.plot(x, mean, label=f"{label} ({trials})", linewidth=1.4)[0]
        ax.fill_between(x, mean - sem, mean + sem, color=line.get_color(), alpha=0.25, linewidth=0)
    if log_x:
        ax.set_xscale("log")
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # episodes, never "2.5"
    ax.set_xlabel("episode" + (" (log scale)" if log_x else ""))
    ax.set_ylabel(f"{measure.per_episode} (mean of {window}-episode blocks)")
    ax.set_title(title, fontsize=9)
    if measure.column == "steps":
        ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
