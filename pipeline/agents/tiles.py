"""CMAC tile coding over the unit hypercube (Albus's CMAC, in the layout of Sutton's `tiles3`).

Every tiling is a uniform grid of `tiles_per_dim` intervals per variable over
[0, 1], shifted by a fraction of one tile width. As in Sutton's `tiles3`
(Miller & Glanz's asymmetric displacements), tiling `t` is shifted in
dimension `i` by `t * (2i + 1) / n_tilings` tile widths (mod 1), so the
tilings do not all line up along the diagonal. A shifted grid needs one extra
interval per variable to cover [0, 1], hence `(tiles_per_dim + 1) ** n_dims`
tiles per tiling. Indices are dense (no hashing): tiling `t` owns the indices
`[t * tiles_per_tiling, (t + 1) * tiles_per_tiling)`.

>>> coder = TileCoder(n_dims=2, n_tilings=14, tiles_per_dim=10)
>>> coder.size
1694
>>> coder.tiles(np.array([0.5, 0.5])).shape
(14,)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np


@numba.njit(cache=True)
def tile_indices(scaled: np.ndarray, offsets: np.ndarray, tiles_per_dim: int, out: np.ndarray) -> None:
    """Write into `out` (n_tilings,) the active tile of every tiling for one scaled state."""
    n_tilings, n_dims = offsets.shape
    side = tiles_per_dim + 1
    per_tiling = side**n_dims
    for t in range(n_tilings):
        index = 0
        stride = 1
        for d in range(n_dims):
            x = min(max(scaled[d], 0.0), 1.0)
            coord = int(np.floor(x * tiles_per_dim + offsets[t, d]))
            coord = min(coord, tiles_per_dim)
            index += coord * stride
            stride *= side
        out[t] = t * per_tiling + index


def asymmetric_offsets(n_tilings: int, n_dims: int) -> np.ndarray:
    """Shift of tiling t in dimension i, in tile widths: `t * (2i + 1) / n_tilings` mod 1."""
    t = np.arange(n_tilings, dtype=np.float64)[:, None]
    odd = 2.0 * np.arange(n_dims, dtype=np.float64)[None, :] + 1.0
    return np.mod(t * odd, n_tilings) / n_tilings


@dataclass(frozen=True)
class TileCoder:
    """Maps a state scaled to [0, 1]^n_dims onto one active tile per tiling."""

    n_dims: int
    """Number of state variables."""
    n_tilings: int = 14
    """Number of overlapping tilings (the paper: 14)."""
    tiles_per_dim: int = 8
    """Intervals per variable of one tiling over [0, 1] (one tile width = 1/tiles_per_dim of the range)."""
    offsets: np.ndarray = field(init=False, repr=False, compare=False)
    """(n_tilings, n_dims) shift of each tiling, in tile widths; derived."""

    def __post_init__(self) -> None:
        if self.n_dims < 1 or self.n_tilings < 1 or self.tiles_per_dim < 1:
            raise ValueError(
                f"TileCoder needs n_dims, n_tilings and tiles_per_dim >= 1, got "
                f"{self.n_dims}, {self.n_tilings}, {self.tiles_per_dim}"
            )
        object.__setattr__(self, "offsets", asymmetric_offsets(self.n_tilings, self.n_dims))

    @property
    def tiles_per_tiling(self) -> int:
        return int((self.tiles_per_dim + 1) ** self.n_dims)

    @property
    def size(self) -> int:
        """Total number of tiles (the length of one action's weight vector)."""
        return self.n_tilings * self.tiles_per_tiling

    def tiles(self, scaled: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The active tile index of every tiling (int64, sorted by tiling) for one scaled state."""
        if out is None:
            out = np.empty(self.n_tilings, dtype=np.int64)
        tile_indices(np.ascontiguousarray(scaled, dtype=np.float64), self.offsets, self.tiles_per_dim, out)
        return out
