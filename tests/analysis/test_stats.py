"""Learning-curve statistics: smoothing, mean and standard error, Welch t-tests, successes."""

from __future__ import annotations

import numpy as np
from scipy import stats as sps

from pipeline.analysis import stats


def test_smooth_blocks_and_episode_numbers() -> None:
    curves = np.arange(2 * 25, dtype=float).reshape(2, 25)
    points = stats.smooth(curves, 10)
    assert points.shape == (2, 2)  # the incomplete last block is dropped
    assert np.allclose(points[0], [4.5, 14.5])
    assert stats.block_episodes(25, 10).tolist() == [10, 20]
    assert stats.smooth(curves[:, :3], 10).shape == (2, 1)  # fewer episodes than a window: one point
    assert stats.block_episodes(3, 10).tolist() == [3]


def test_mean_sem_and_nan_padding() -> None:
    curves = stats.stack([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    assert np.isnan(curves[1, 2])
    mean, sem = stats.mean_sem(curves)
    assert np.allclose(mean, [2.0, 3.0, 3.0])
    assert np.allclose(sem[:2], np.std([1.0, 3.0], ddof=1) / np.sqrt(2))
    assert sem[2] == 0.0  # one trial reached it: no spread


def test_welch_matches_scipy_and_direction() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(100, 5, size=(12, 4))
    b = rng.normal(140, 20, size=(12, 4))
    b[:, 3] = a[:, 3] + rng.normal(0, 1, size=12)
    tests = stats.welch(a, b)
    expected = sps.ttest_ind(a[:, 0], b[:, 0], equal_var=False)
    assert np.isclose(tests.p[0], expected.pvalue) and np.isclose(tests.t[0], expected.statistic)
    assert tests.a_better()[:3].all() and not tests.b_better().any()
    assert not tests.significant[3]


def test_welch_constant_equal_curves_are_not_significant() -> None:
    a = np.full((3, 2), 500.0)
    tests = stats.welch(a, a.copy())
    assert not tests.significant.any()


def test_successes() -> None:
    assert stats.successes([True, False, True]) == 2
