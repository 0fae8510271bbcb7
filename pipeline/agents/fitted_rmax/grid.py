"""The state sample X and the value averager phi^X.

X is a uniform grid over the unit hypercube (every variable scaled by its
range), `points[k]` values per variable including both ends, plus the two
dummy states `s_opt` (value V_max) and `s_term` (absorbing, value 0), which
the model handles implicitly: an unknown (x, a) is worth V_max, terminal mass
is worth 0.

phi^X is multilinear interpolation over the 2^k grid corners around a point
(the original code's choice). A point outside [0, 1] in some variable is
clamped to the boundary first, i.e. it takes the value of the nearest point of
the boundary cell: relative effects may step a little past the range, the
grid has no values there to extrapolate from.

Because successors are one-step effects, every model row of x only
references grid points within one cell of x in each variable: the rows are
stored densely over that 3^k "stencil" of offsets around x.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numba as nb
import numpy as np


class GridArrays(NamedTuple):
    """The grid as the kernels read it (`StateGrid.arrays()`)."""

    states: np.ndarray
    """(N, k) scaled coordinates of the grid points."""
    coords: np.ndarray
    """(N, k) their integer coordinates."""
    points: np.ndarray
    """(k,) points per variable."""
    strides: np.ndarray
    """(k,) flat-index strides."""
    neighbours: np.ndarray
    """(N, 3^k) int32 flat index of x + offset, -1 outside the grid."""
    center: int
    """The stencil offset of x itself."""


class StateGrid:
    """A uniform grid over [0, 1]^k with `points[i]` values in variable i."""

    def __init__(self, points: tuple[int, ...]) -> None:
        if not points or min(points) < 2:
            raise ValueError(f"grid needs at least 2 points per variable, got {points}")
        self.points = np.asarray(points, dtype=np.int64)
        self.dims = len(points)
        self.size = int(np.prod(self.points))
        self.spacing = 1.0 / (self.points - 1)
        # Flat index = sum(i_k * strides_k), last variable fastest.
        self.strides = np.ones(self.dims, dtype=np.int64)
        for k in range(self.dims - 2, -1, -1):
            self.strides[k] = self.strides[k + 1] * self.points[k + 1]
        self.index = np.array(list(itertools.product(*[range(n) for n in points])), dtype=np.int64)
        self.states = self.index * self.spacing  # (size, dims) scaled coordinates
        self.offsets = np.array(list(itertools.product((-1, 0, 1), repeat=self.dims)), dtype=np.int64)
        self.width = len(self.offsets)  # 3^k
        self.center = self.width // 2  # the all-zero offset; offset o and width-1-o are opposites
        self.neighbours = self._neighbours()

    def _neighbours(self) -> np.ndarray:
        """(size, 3^k) flat index of x + offset, -1 outside the grid (int32, like the compact rows)."""
        out = np.empty((self.size, self.width), dtype=np.int32)
        for o, offset in enumerate(self.offsets):  # one offset at a time: no (size, 3^k, k) temporary
            idx = self.index + offset
            inside = np.all((idx >= 0) & (idx < self.points), axis=1)
            out[:, o] = np.where(inside, idx @ self.strides, -1)
        return out

    def arrays(self) -> GridArrays:
        """The grid's arrays under their names, as the kernels take them."""
        return GridArrays(
            states=self.states, coords=self.index, points=self.points, strides=self.strides,
            neighbours=self.neighbours, center=self.center,
        )  # fmt: skip

    def flat(self, index: np.ndarray) -> np.ndarray:
        """Flat index of integer grid coordinates (..., dims)."""
        return (np.asarray(index) * self.strides).sum(axis=-1)


@nb.njit(cache=True)
def corner_weights(
    y: np.ndarray, points: np.ndarray, strides: np.ndarray, out_idx: np.ndarray, out_w: np.ndarray
) -> None:
    """Multilinear weights of the 2^k corners around y (scaled, clamped to [0, 1]).

    Writes 2^k flat indices and weights (summing to 1) into `out_idx`, `out_w`.
    """
    k = y.shape[0]
    lows = np.empty(k, dtype=np.int64)
    fracs = np.empty(k)
    _cell_of(y, points, lows, fracs)
    for c in range(1 << k):
        out_w[c], out_idx[c] = _corner(c, lows, fracs, strides)


@nb.njit(cache=True)
def interpolate(values: np.ndarray, y: np.ndarray, points: np.ndarray, strides: np.ndarray) -> float:
    """phi^X: the multilinear interpolation of grid `values` at the scaled point y."""
    k = y.shape[0]
    return interpolate_with(values, y, points, strides, np.empty(k, dtype=np.int64), np.empty(k))


@nb.njit(cache=True)
def interpolate_with(
    values: np.ndarray,
    y: np.ndarray,
    points: np.ndarray,
    strides: np.ndarray,
    lows: np.ndarray,
    fracs: np.ndarray,
) -> float:
    """`interpolate` with its scratch given (k entries each): no allocation, for the per-instance loop of
    acting."""
    _cell_of(y, points, lows, fracs)
    total = 0.0
    for c in range(1 << y.shape[0]):
        w, f = _corner(c, lows, fracs, strides)
        if w != 0.0:
            total += w * values[f]
    return total


@nb.njit(cache=True)
def _cell_of(y: np.ndarray, points: np.ndarray, lows: np.ndarray, fracs: np.ndarray) -> None:
    """The grid cell around y (clamped to [0, 1]): its lowest corner's coordinates, y's fractions in it."""
    for d in range(y.shape[0]):
        n1 = points[d] - 1
        u = min(max(y[d], 0.0), 1.0) * n1
        lo = min(int(np.floor(u)), n1 - 1)
        lows[d] = lo
        fracs[d] = u - lo


@nb.njit(cache=True)
def _corner(c: int, lows: np.ndarray, fracs: np.ndarray, strides: np.ndarray) -> tuple[float, int]:
    """Corner c of that cell (bit d: upper in variable d): its multilinear weight and flat index."""
    w = 1.0
    f = 0
    for d in range(lows.shape[0]):
        if (c >> d) & 1:
            w *= fracs[d]
            f += (lows[d] + 1) * strides[d]
        else:
            w *= 1.0 - fracs[d]
            f += lows[d] * strides[d]
    return w, f
