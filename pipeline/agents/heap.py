"""An indexed binary max-heap of grid states keyed by their pending residual bound (prioritized sweeping).

`pos[x]` is x's slot in `heap`, -1 when x is not queued; keys live in the
caller's `key` array and may only grow while x is queued (`raise_key`).
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _sift_up(heap: np.ndarray, pos: np.ndarray, key: np.ndarray, i: int) -> None:
    x = heap[i]
    while i > 0:
        parent = (i - 1) >> 1
        if key[heap[parent]] >= key[x]:
            break
        heap[i] = heap[parent]
        pos[heap[i]] = i
        i = parent
    heap[i] = x
    pos[x] = i


@nb.njit(cache=True)
def raise_key(heap: np.ndarray, pos: np.ndarray, key: np.ndarray, size: int, x: int) -> int:
    """Queue x, or move it up after its key grew; return the new size."""
    if pos[x] < 0:
        heap[size] = x
        pos[x] = size
        size += 1
    _sift_up(heap, pos, key, pos[x])
    return size


@nb.njit(cache=True)
def pop_max(heap: np.ndarray, pos: np.ndarray, key: np.ndarray, size: int) -> int:
    """Remove the state with the largest key (the caller reads it from heap[0] first); return the new size."""
    top = heap[0]
    pos[top] = -1
    size -= 1
    if size == 0:
        return 0
    x = heap[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and key[heap[child + 1]] > key[heap[child]]:
            child += 1
        if key[heap[child]] <= key[x]:
            break
        heap[i] = heap[child]
        pos[heap[i]] = i
        i = child
    heap[i] = x
    pos[x] = i
    return size
