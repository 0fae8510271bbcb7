"""phi^X: multilinear interpolation over the grid."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.agents.fitted_rmax.grid import StateGrid, corner_weights, interpolate


@pytest.fixture
def grid() -> StateGrid:
    return StateGrid((4, 3, 5))


def test_weights_sum_to_one_and_reproduce_the_point(grid: StateGrid) -> None:
    rng = np.random.default_rng(0)
    idx, w = np.zeros(8, dtype=np.int64), np.zeros(8)
    for y in rng.random((50, 3)):
        corner_weights(y, grid.points, grid.strides, idx, w, grid.period)
        assert np.isclose(w.sum(), 1.0)
        assert np.all(w >= 0)
        assert np.allclose(w @ grid.states[idx], y)  # linear functions are interpolated exactly


def test_exact_at_grid_points(grid: StateGrid) -> None:
    values = np.random.default_rng(1).normal(size=grid.size)
    for x in range(grid.size):
        assert np.isclose(
            interpolate(values, grid.states[x], grid.points, grid.strides, grid.period), values[x]
        )


def test_outside_the_grid_is_clamped_to_the_boundary(grid: StateGrid) -> None:
    values = grid.states @ np.array([1.0, 10.0, 100.0])
    inside = np.array([1.0, 0.5, 0.0])
    outside = np.array([1.2, 0.5, -0.3])
    got = interpolate(values, outside, grid.points, grid.strides, grid.period)
    assert np.isclose(got, interpolate(values, inside, grid.points, grid.strides, grid.period))
    assert np.isclose(got, 1.0 + 5.0)


def test_bad_grid_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least 2 points"):
        StateGrid((4, 1))
