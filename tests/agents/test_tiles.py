"""CMAC tile coding: one tile per tiling, in range, shared by nearby states."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.agents.tiles import TileCoder, asymmetric_offsets


@pytest.mark.parametrize("n_dims", [2, 4])
def test_one_tile_per_tiling_and_indices_in_range(n_dims: int) -> None:
    coder = TileCoder(n_dims=n_dims, n_tilings=14, tiles_per_dim=10)
    rng = np.random.default_rng(0)
    states = np.vstack([rng.random((200, n_dims)), np.zeros(n_dims), np.ones(n_dims)])
    for s in states:
        tiles = coder.tiles(s)
        assert tiles.shape == (14,)
        tiling = tiles // coder.tiles_per_tiling
        assert np.array_equal(tiling, np.arange(14))  # exactly one tile in each tiling
        assert tiles.min() >= 0 and tiles.max() < coder.size


def test_nearby_states_share_tiles_far_states_do_not() -> None:
    coder = TileCoder(n_dims=4)
    s = np.array([0.31, 0.52, 0.77, 0.18])
    near = coder.tiles(s + 0.005)
    far = coder.tiles(s + 0.4)
    shared_near = len(set(coder.tiles(s)) & set(near))
    assert shared_near >= 9  # a shift of 1/25 tile width per variable moves few tilings
    assert len(set(coder.tiles(s)) & set(far)) == 0
    # Sharing falls with distance: generalization is local.
    shared = [len(set(coder.tiles(s)) & set(coder.tiles(s + d))) for d in (0.0, 0.02, 0.05, 0.08, 0.13)]
    assert shared[0] == 14
    assert all(a >= b for a, b in itertools.pairwise(shared))
    assert shared[-1] == 0


def test_offsets_are_asymmetric_fractions_of_a_tile() -> None:
    off = asymmetric_offsets(14, 4)
    assert off.shape == (14, 4)
    assert np.all((off >= 0) & (off < 1))
    assert np.allclose(off[1], np.array([1, 3, 5, 7]) / 14)
    assert len({tuple(row) for row in off}) == 14  # every tiling shifted differently


def test_out_of_range_states_are_clipped_onto_the_edge_tiles() -> None:
    coder = TileCoder(n_dims=2)
    assert np.array_equal(coder.tiles(np.array([-0.5, 1.5])), coder.tiles(np.array([0.0, 1.0])))


def test_bad_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="tiles_per_dim"):
        TileCoder(n_dims=2, tiles_per_dim=0)
