"""The compact rows' heap: rows rewritten in any order, the heap grown and repacked, read back intact."""

from __future__ import annotations

import itertools

import numpy as np

from pipeline.agents.fitted_rmax.compact import CompactRows, compact_rows, empty_compact_rows, repack
from pipeline.agents.fitted_rmax.rows import RowStats, Stencil

N, ACTIONS, WIDTH, CENTER = 10, 3, 9, 4


def _write(rows: CompactRows, a: int, xs: np.ndarray, dense: Stencil, nbr: np.ndarray) -> CompactRows:
    """compact_rows, growing (and repacking) the heap as the model does until it has room."""
    stats = RowStats(np.zeros(N), np.zeros(N), np.ones(N, np.bool_), np.zeros(N, np.int64))
    while (need := compact_rows(a, xs, dense, stats, nbr, CENTER, rows)) != (0, 0):
        size = 2 * need[0]
        heap = np.zeros(size, np.int32), np.zeros(size), np.zeros(size, np.int32)
        end = repack(rows, *heap)
        rows = rows._replace(row_idx=heap[0], row_p=heap[1], row_off=heap[2])
        rows.used[0] = end
    return rows


def test_rows_read_back_as_written_through_moves_growth_and_repacking() -> None:
    rng = np.random.default_rng(0)
    nbr = rng.integers(0, N, size=(N, WIDTH))
    rows, want = empty_compact_rows(N, ACTIONS), {}
    for _ in range(300):
        a = int(rng.integers(ACTIONS))
        xs = rng.choice(N, size=int(rng.integers(1, 5)), replace=False).astype(np.int64)
        density = rng.random()  # rows grow and shrink: extents move, and are reused
        P = np.where(rng.random((len(xs), WIDTH)) < density, rng.random((len(xs), WIDTH)), 0.0)
        far_idx = np.where(rng.random((len(xs), 2)) < density / 2, rng.integers(0, N, (len(xs), 2)), -1)
        far_idx[:, 1] = np.where(far_idx[:, 0] < 0, -1, far_idx[:, 1])  # a far list ends at its first -1
        far_p = rng.random((len(xs), 2))
        rows = _write(rows, a, xs, Stencil(P, far_idx, far_p), nbr)
        for t, x in enumerate(xs):
            stencil = [(nbr[x, o], P[t, o], o) for o in range(WIDTH) if o != CENTER and P[t, o] != 0.0]
            far = [(far_idx[t, j], far_p[t, j], -1) for j in range(2) if far_idx[t, j] >= 0]
            want[int(x), a] = stencil + far
        for (x, c), entries in want.items():
            s, k = rows.row_start[x, c], rows.row_n[x, c]
            got = list(
                zip(rows.row_idx[s : s + k], rows.row_p[s : s + k], rows.row_off[s : s + k], strict=True)
            )
            assert got == entries, (x, c)
            assert rows.ext[x] <= s and s + k <= rows.ext[x] + rows.ext_cap[x]  # within x's extent
    extents = sorted((rows.ext[x], rows.ext[x] + rows.ext_cap[x]) for x in range(N) if rows.ext[x] >= 0)
    assert all(b0 >= a1 for (_, a1), (b0, _) in itertools.pairwise(extents))  # no two overlap
