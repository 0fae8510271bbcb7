"""The nearest-first query's top-K buffer: (distance, index) pairs kept as a max-heap, sorted at the end.

Pairs are ordered by distance, ties by index (as the brute force breaks
them). While the query runs, the buffer's farthest pair sits at position 0,
so that a closer one replaces it in O(log K) (a sorted buffer shifts half of
its K entries per insertion); `sort_ascending` then leaves them nearest
first, exactly the order a sorted buffer would have.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _after(d1: float, i1: int, d2: float, i2: int) -> bool:
    """(d1, i1) comes after (d2, i2): farther, or as far with a higher index."""
    return d1 > d2 or (d1 == d2 and i1 > i2)


@nb.njit(cache=True)
def _sift_down(idx: np.ndarray, dist: np.ndarray, n: int, i: int, d: float) -> None:
    """Put (d, i) at the root of the n-entry heap and move it down to its place."""
    pos = 0
    while True:
        child = 2 * pos + 1
        if child >= n:
            break
        if child + 1 < n and _after(dist[child + 1], idx[child + 1], dist[child], idx[child]):
            child += 1
        if not _after(dist[child], idx[child], d, i):
            break
        dist[pos], idx[pos] = dist[child], idx[child]
        pos = child
    dist[pos], idx[pos] = d, i


@nb.njit(cache=True)
def offer(i: int, d: float, idx: np.ndarray, dist: np.ndarray, count: int) -> int:
    """Offer (d, i) to the heap of `count` entries (capacity K = len(idx)); return the new count.

    Once K are kept, (d, i) replaces the farthest if it comes before it.
    """
    if count == idx.shape[0]:
        if _after(dist[0], idx[0], d, i):
            _sift_down(idx, dist, count, i, d)
        return count
    pos = count
    while pos > 0:
        parent = (pos - 1) >> 1
        if not _after(d, i, dist[parent], idx[parent]):
            break
        dist[pos], idx[pos] = dist[parent], idx[parent]
        pos = parent
    dist[pos], idx[pos] = d, i
    return count + 1


@nb.njit(cache=True)
def sort_ascending(idx: np.ndarray, dist: np.ndarray, count: int) -> None:
    """Turn the heap of `count` entries into the pairs nearest first (heapsort, in place)."""
    for end in range(count - 1, 0, -1):
        d, i = dist[end], idx[end]
        dist[end], idx[end] = dist[0], idx[0]
        _sift_down(idx, dist, end, i, d)
