"""phi^S on hand-made instances: weights, nearest-first cutoff, threshold, incremental == brute force."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.agents.fitted_rmax.averager import Lists, cutoff, insert_instance, nearest_first, reach_bound
from pipeline.agents.fitted_rmax.buckets import BUCKET_CELLS, SUB, BucketIndex, bucket_nearest_first


def _brute(
    q: np.ndarray, states: np.ndarray, b: float, mf: float, mw: float = 0.0
) -> tuple[list[int], float]:
    k = int(np.floor(1 / mf)) + 2
    idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
    inc, total = nearest_first(q, states, len(states), b * b, mf, mw, idx, dist, np.zeros(q.shape[0]))
    return idx[:inc].tolist(), total


def test_weights_are_gaussian_in_scaled_euclidean_distance() -> None:
    states = np.array([[0.3, 0.4]])  # distance 0.5 from the origin
    idx, total = _brute(np.zeros(2), states, b=0.4, mf=0.1)
    assert idx == [0]
    assert np.isclose(total, np.exp(-((0.5 / 0.4) ** 2)))


def test_nearest_first_stops_at_the_first_instance_below_min_fraction() -> None:
    # Distances 0, 0.1, 0.2, 0.5, 0.05: nearest first is 0, 4, 1, 2, 3.
    states = np.array([[0.0], [0.1], [0.2], [0.5], [0.05]])
    b, mf = 0.2, 0.1
    w = np.exp(-((np.array([0.0, 0.05, 0.1, 0.2, 0.5]) / b) ** 2))
    idx, total = _brute(np.zeros(1), states, b, mf)
    # 0.5 has weight 0.0019 < 0.1 * (sum of the other four): it is cut, and so would be anything after it.
    assert idx == [0, 4, 1, 2]
    assert np.isclose(total, w[:4].sum())
    included, cut_total = cutoff(np.array([0.0, 0.05, 0.1, 0.2, 0.5]), 5, b * b, mf)
    assert included == 4 and np.isclose(cut_total, total)


def test_the_cutoff_is_against_the_cumulative_weight_so_far() -> None:
    # Weights 1, then 0.095 (< 0.1 * 1): cut at once even though a later one is heavier than 0.095 alone.
    d_second = 0.4 * np.sqrt(-np.log(0.095))
    included, total = cutoff(np.array([0.0, d_second, d_second]), 3, 0.16, 0.1)
    assert included == 1 and np.isclose(total, 1.0)


def test_min_weight_drops_far_instances_but_keeps_the_nearest_within_range() -> None:
    b = 1 / 16
    states = np.array([[0.2], [0.1]])  # weights exp(-10.24) and exp(-2.56) = 0.077
    idx, total = _brute(np.zeros(1), states, b, mf=0.01, mw=0.01)
    assert idx == [1] and np.isclose(total, np.exp(-2.56))


def test_incremental_lists_equal_brute_force() -> None:
    rng = np.random.default_rng(3)
    grid = rng.random((40, 3))
    b, mf = 0.3, 0.1
    k = int(np.floor(1 / mf)) + 2
    heap = 40 * k * 4  # room for every list to move a few times
    lists = Lists(
        np.full(40, -1, dtype=np.int64), np.zeros(40, dtype=np.int64), np.zeros(heap, dtype=np.int32),
        np.full(heap, np.inf), np.zeros(40, dtype=np.int64), np.zeros(40), np.full(40, np.inf),
        np.zeros(1, dtype=np.int64), k,
    )  # fmt: skip
    changed = np.zeros(40, dtype=np.int64)
    states = rng.random((300, 3))
    for i, s in enumerate(states):
        insert_instance(grid, s, i, b * b, mf, 0.0, lists, changed, np.zeros(grid.shape[1]))
    assert (lists.slot >= 0).all() and lists.used[0] <= heap  # every point reached
    for x in range(40):
        idx, total = _brute(grid[x], states, b, mf)
        start = lists.slot[x]
        assert lists.cnt[x] <= lists.cap[x] <= k
        assert lists.idx[start : start + lists.cnt[x]].tolist() == idx
        assert np.isclose(lists.wsum[x], total)


def test_lists_are_allocated_only_where_instances_reach() -> None:
    b, mw = 1 / 16, 0.01
    grid = np.linspace(0.0, 1.0, 17)[:, None]
    lists = Lists(
        np.full(17, -1, dtype=np.int64), np.zeros(17, dtype=np.int64), np.zeros(17 * 5, dtype=np.int32),
        np.full(17 * 5, np.inf), np.zeros(17, dtype=np.int64), np.zeros(17), np.full(17, np.inf),
        np.zeros(1, dtype=np.int64), 5,
    )  # fmt: skip
    changed = np.zeros(17, dtype=np.int64)
    n = insert_instance(grid, np.array([0.5]), 0, b * b, 0.01, mw, lists, changed, np.zeros(1))
    reached = sorted(changed[:n])
    assert reached == [6, 7, 8, 9, 10]  # within b sqrt(ln 100) = 0.134 of 0.5
    assert (lists.slot >= 0).sum() == 5 and lists.used[0] == 5 * 3  # five lists of one, room for three
    assert n <= reach_bound(np.array([17]), b * b, mw) < 17


def test_total_weight_below_the_threshold_makes_x_a_optimistic() -> None:
    from pipeline import tasks
    from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
    from pipeline.agents.fitted_rmax.model import FittedModel

    spec = tasks.get_spec("mc2d-standard")
    model = FittedModel(spec, FittedRMaxConfig(grid_points=3, breadth=0.3))
    x = model.grid.states[4]
    raw = spec.unscale(x)
    model.add(raw, 1, -1.0, raw + np.array([0.01, 0.001]), False)
    assert model.row_stats.known[1, 4] and np.isclose(model.wsum[1, 4], 1.0)  # weight exp(0) = 1 reaches 1.0
    others = np.arange(9) != 4
    assert np.all(model.wsum[1, others] < 1) and not model.row_stats.known[1, others].any()
    assert not model.row_stats.known[[0, 2]].any()
    V = np.full(model.grid.size, -7.0)
    q = model.evaluate(raw, V)
    assert q[0] == q[2] == 0.0  # unknown: V_max
    assert np.isclose(q[1], -1.0 + -7.0)  # known: reward plus the interpolated successor value


@pytest.mark.parametrize(
    ("dims", "b", "mf", "mw"), [(2, 1 / 16, 0.01, 0.01), (4, 0.4, 0.1, 0.0), (2, 0.1, 0.1, 0.0)]
)
def test_bucket_query_equals_brute_force(dims: int, b: float, mf: float, mw: float) -> None:
    rng = np.random.default_rng(dims)
    cells = BUCKET_CELLS[dims]
    states = np.concatenate([rng.random((400, dims)) * 0.5, np.repeat(rng.random((5, dims)), 4, axis=0)])
    index = BucketIndex.of(states, len(states), cells)
    k = int(np.floor(1 / mf)) + 2
    for q in np.concatenate([rng.random((30, dims)), states[-20:]]):
        want = _brute(q, states, b, mf, mw)
        idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
        inc, total = bucket_nearest_first(
            q, states, index.arrays(), cells, b * b, mf, mw, idx, dist, np.zeros(q.shape[0])
        )
        assert idx[:inc].tolist() == want[0]
        assert np.isclose(total, want[1])


@pytest.mark.parametrize(
    ("dims", "b", "mf", "mw"), [(4, 0.4, 0.1, 0.0), (2, 1 / 16, 0.01, 0.01), (3, 0.2, 0.1, 0.0)]
)
def test_bucket_query_skips_far_cells_without_changing_the_answer(
    dims: int, b: float, mf: float, mw: float
) -> None:
    # Dense clusters (as along a learned trajectory: the cells near q hold far more than K instances,
    # so most neighbouring cells are skipped), some so dense that their cells are split, one of them
    # in a corner (split edge cells reach beyond [0, 1]), exact duplicates, states beyond [0, 1].
    rng = np.random.default_rng(7 + dims)
    cells = BUCKET_CELLS[dims]
    centres = np.concatenate([rng.random((6, dims)), np.full((1, dims), 0.999)])
    spread = [0.02] * 4 + [0.002] * 3
    pairs = zip(centres, spread, strict=True)
    dense = np.concatenate([c + rng.normal(0, sd, (700, dims)) for c, sd in pairs])
    outside = rng.uniform(-0.2, 1.2, (200, dims))
    states = np.concatenate([dense, outside, np.repeat(dense[:3], 15, axis=0), dense[-300:] + 0.003])
    index = BucketIndex.of(states, len(states), cells)
    assert index.splits >= 2  # the tight clusters' cells are split, and the split is what is tested
    on_faces = np.round(rng.random((10, dims)) * cells) / cells  # exactly on cell boundaries
    fine = cells * SUB  # sub-cell faces next to the tight clusters, and just either side of them
    faces = np.round(centres[-3:] * fine) / fine
    sub_faces = np.concatenate([faces + e for e in (0.0, 1e-4, -1e-4, 0.0015, -0.0015)])
    queries = np.concatenate(
        [centres + rng.normal(0, 0.001, centres.shape), centres + rng.normal(0, 0.01, centres.shape),
         states[:3], states[-5:], on_faces, sub_faces, outside[:5], np.full((1, dims), 1.05)]
    )  # fmt: skip
    k = int(np.floor(1 / mf)) + 2
    for q in queries:
        idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
        inc, total = nearest_first(q, states, len(states), b * b, mf, mw, idx, dist, np.zeros(q.shape[0]))
        bidx, bdist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
        binc, btotal = bucket_nearest_first(
            q, states, index.arrays(), cells, b * b, mf, mw, bidx, bdist, np.zeros(q.shape[0])
        )
        assert (binc, bidx[:binc].tolist(), bdist[:binc].tolist()) == (
            inc,
            idx[:inc].tolist(),
            dist[:inc].tolist(),
        )
        assert btotal == total  # the same weights summed in the same order
