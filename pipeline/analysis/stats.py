"""Statistics of learning curves across trials: means, standard errors, smoothing, Welch t-tests.

A curve set is a (trials, episodes) array of one measure per episode (steps,
or return: `measure.py`); a shorter trial is padded with NaN and left out of
the points it did not reach.

>>> curves = np.array([[500.0, 400, 300, 200], [500, 300, 300, 100]])
>>> smooth(curves, 2)
array([[450., 250.],
       [400., 200.]])
>>> mean, sem = mean_sem(smooth(curves, 2))
>>> mean.tolist(), sem.tolist()
([425.0, 225.0], [25.0, 25.0])
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps


def stack(curves: Sequence[np.ndarray]) -> np.ndarray:
    """(trials, episodes) float array from per-trial curves of possibly different lengths (NaN-padded)."""
    if not curves:
        return np.zeros((0, 0))
    width = max(len(c) for c in curves)
    out = np.full((len(curves), width), np.nan)
    for i, c in enumerate(curves):
        out[i, : len(c)] = c
    return out


def smooth(curves: np.ndarray, window: int = 10) -> np.ndarray:
    """Average each trial over consecutive blocks of `window` episodes (the paper's plotted points).

    A last, incomplete block is dropped unless it is the only one.
    """
    trials, episodes = curves.shape
    blocks = max(1, episodes // window) if episodes else 0
    used = min(episodes, blocks * window)
    if blocks and used < window:  # fewer episodes than one window: one block of what there is
        return np.nanmean(curves, axis=1, keepdims=True)
    with np.errstate(invalid="ignore"), _quiet_nanmean():
        return np.nanmean(curves[:, :used].reshape(trials, blocks, window), axis=2)


def block_episodes(episodes: int, window: int = 10) -> np.ndarray:
    """The episode number (1-based, the block's last episode) of each smoothed point."""
    blocks = max(1, episodes // window) if episodes else 0
    return np.minimum(np.arange(1, blocks + 1) * window, episodes)


def mean_sem(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean across trials and its standard error (sample std / sqrt(n)) at every point."""
    with _quiet_nanmean():
        mean = np.nanmean(curves, axis=0)
        n = np.sum(~np.isnan(curves), axis=0)
        std = np.nanstd(curves, axis=0, ddof=1) if curves.shape[0] > 1 else np.zeros(curves.shape[1])
    sem = np.where(n > 1, std / np.sqrt(np.maximum(n, 1)), 0.0)
    return mean, sem


@dataclass(frozen=True)
class PointTests:
    """Welch t-tests of two curve sets at every smoothed point."""

    t: np.ndarray
    """t statistic of a - b per point (NaN where undefined, e.g. both constant and equal)."""
    p: np.ndarray
    """Two-sided p-value per point (NaN where undefined)."""
    alpha: float = 0.05
    """Significance level."""
    lower_is_better: bool = True
    """Which way is better: fewer (steps) or more (return)."""

    @property
    def significant(self) -> np.ndarray:
        return np.nan_to_num(self.p, nan=1.0) < self.alpha

    def a_better(self) -> np.ndarray:
        """Points where a is significantly better than b (fewer steps, or a higher return)."""
        return self.significant & ((self.t < 0) if self.lower_is_better else (self.t > 0))

    def b_better(self) -> np.ndarray:
        return self.significant & ((self.t > 0) if self.lower_is_better else (self.t < 0))


def welch(a: np.ndarray, b: np.ndarray, alpha: float = 0.05, lower_is_better: bool = True) -> PointTests:
    """`scipy.stats.ttest_ind(equal_var=False)` per point of two (trials, points) arrays; which of them is
    better at a point follows `lower_is_better`."""
    points = min(a.shape[1], b.shape[1])
    with np.errstate(all="ignore"), _quiet_nanmean():
        result = sps.ttest_ind(a[:, :points], b[:, :points], axis=0, equal_var=False, nan_policy="omit")
    return PointTests(
        np.asarray(result.statistic, dtype=float),
        np.asarray(result.pvalue, dtype=float),
        alpha,
        lower_is_better,
    )


def successes(finals: Sequence[bool]) -> int:
    """How many trials' final policy succeeds (their last episode did, by the task's rule)."""
    return sum(bool(g) for g in finals)


def median_first_success(firsts: Sequence[int | None]) -> float:
    """Median first successful episode over trials (one that never succeeded counts as infinite); NaN if
    none."""
    found = [np.inf if f is None else f for f in firsts]
    return float(np.median(found)) if found else float("nan")


def fmt(x: float, spec: str = ".1f") -> str:
    """A number for a table: empty if NaN, "never" if infinite (a first success never reached)."""
    return "" if np.isnan(x) else ("never" if np.isinf(x) else format(x, spec))


@contextmanager
def _quiet_nanmean() -> Iterator[None]:
    """Silence numpy's 'mean of empty slice' warnings, which NaN padding makes expected."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield
