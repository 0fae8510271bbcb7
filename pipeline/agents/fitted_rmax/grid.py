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

A variable that wraps (`Variable.period`, its range one period: scaled period
1) is a circle: its `points` values are `i / points`, i < points (0 and 1 are
the same state, so 1 is not a grid value), a point is reduced modulo 1 first,
and the cell past the last value reaches across the seam to the first
(`period[d] = 1`; 0 for a line, where nothing changes). Its grid neighbours
wrap alike, so a stencil offset of -1 from the first value is the last one.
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
    period: np.ndarray
    """(k,) scaled period per variable: 1 where it wraps, 0 for a line."""


class StateGrid:
    """A uniform grid over [0, 1]^k with `points[i]` values in variable i (over [0, 1) where it wraps)."""

    def __init__(self, points: tuple[int, ...], wraps: tuple[bool, ...] | None = None) -> None:
        if not points or min(points) < 2:
            raise ValueError(f"grid needs at least 2 points per variable, got {points}")
        wraps = wraps or (False,) * len(points)
        if len(wraps) != len(points) or any(w and n < 3 for w, n in zip(wraps, points, strict=True)):
            raise ValueError(f"a variable that wraps needs at least 3 grid points, got {points}")
        self.points = np.asarray(points, dtype=np.int64)
        self.period = np.array([1.0 if w else 0.0 for w in wraps])
        self.dims = len(points)
        self.size = int(np.prod(self.points))
        self.spacing = np.where(self.period > 0, 1.0 / self.points, 1.0 / (self.points - 1))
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
            idx = np.where(self.period > 0, (self.index + offset) % self.points, self.index + offset)
            inside = np.all((idx >= 0) & (idx < self.points), axis=1)
            out[:, o] = np.where(inside, idx @ self.strides, -1)
        return out

    def arrays(self) -> GridArrays:
        """The grid's arrays under their names, as the kernels take them."""
        return GridArrays(
            states=self.states, coords=self.index, points=self.points, strides=self.strides,
            neighbours=self.neighbours, center=self.center, period=self.period,
        )  # fmt: skip

    def flat(self, index: np.ndarray) -> np.ndarray:
        """Flat index of integer grid coordinates (..., dims)."""
        return (np.asarray(index) * self.strides).sum(axis=-1)


@nb.njit(cache=True)
def corner_weights(
    y: np.ndarray,
    points: np.ndarray,
    strides: np.ndarray,
    out_idx: np.ndarray,
    out_w: np.ndarray,
    period: np.ndarray,
) -> None:
    """Multilinear weights of the 2^k corners around y (scaled, clamped to [0, 1], or wrapped).

    Writes 2^k flat indices and weights (summing to 1) into `out_idx`, `out_w`.
    """
    k = y.shape[0]
    lows = np.empty(k, dtype=np.int64)
    fracs = np.empty(k)
    _cell_of(y, points, lows, fracs, period)
    for c in range(1 << k):
        out_w[c], out_idx[c] = _corner(c, lows, fracs, strides, points)


@nb.njit(cache=True)
def interpolate(
    values: np.ndarray, y: np.ndarray, points: np.ndarray, strides: np.ndarray, period: np.ndarray
) -> float:
    """phi^X: the multilinear interpolation of grid `values` at the scaled point y."""
    k = y.shape[0]
    return interpolate_with(values, y, points, strides, np.empty(k, dtype=np.int64), np.empty(k), period)


@nb.njit(cache=True)
def interpolate_with(
    values: np.ndarray,
    y: np.ndarray,
    points: np.ndarray,
    strides: np.ndarray,
    lows: np.ndarray,
    fracs: np.ndarray,
    period: np.ndarray,
) -> float:
    """`interpolate` with its scratch given (k entries each): no allocation, for the per-instance loop of
    acting."""
    _cell_of(y, points, lows, fracs, period)
    total = 0.0
    for c in range(1 << y.shape[0]):
        w, f = _corner(c, lows, fracs, strides, points)
        if w != 0.0:
            total += w * values[f]
    return total


@nb.njit(cache=True)
def wrap_unit(u: float) -> float:
    """u reduced modulo 1 into [0, 1) (a scaled coordinate of a variable that wraps)."""
    u = u - np.floor(u)
    return 0.0 if u >= 1.0 else u  # -1e-17 - floor(-1e-17) rounds to 1.0


@nb.njit(cache=True)
def cell_in(y: float, n: int, period: float) -> tuple[int, float]:
    """The grid cell of the scaled coordinate y in a variable of n values: its lower value's index and
    y's fraction in it. A line clamps y to [0, 1]; a circle (period 1) wraps it, its last cell reaching
    across the seam (the upper value of cell n - 1 is value 0, `upper_in`)."""
    if period > 0.0:
        u = wrap_unit(y) * n
        lo = min(int(np.floor(u)), n - 1)
        return lo, u - lo
    n1 = n - 1
    u = min(max(y, 0.0), 1.0) * n1
    lo = min(int(np.floor(u)), n1 - 1)
    return lo, u - lo


@nb.njit(cache=True)
def _cell_of(
    y: np.ndarray, points: np.ndarray, lows: np.ndarray, fracs: np.ndarray, period: np.ndarray
) -> None:
    """The grid cell around y (clamped to [0, 1], or wrapped): its lowest corner's coordinates, y's
    fractions in it."""
    for d in range(y.shape[0]):
        lows[d], fracs[d] = cell_in(y[d], points[d], period[d])


@nb.njit(cache=True)
def _corner(
    c: int, lows: np.ndarray, fracs: np.ndarray, strides: np.ndarray, points: np.ndarray
) -> tuple[float, int]:
    """Corner c of that cell (bit d: upper in variable d): its multilinear weight and flat index (an
    upper corner past the last value is the first: only a wrapping variable's cell has one)."""
    w = 1.0
    f = 0
    for d in range(lows.shape[0]):
        if (c >> d) & 1:
            w *= fracs[d]
            up = lows[d] + 1
            f += (up if up < points[d] else 0) * strides[d]
        else:
            w *= 1.0 - fracs[d]
            f += lows[d] * strides[d]
    return w, f
