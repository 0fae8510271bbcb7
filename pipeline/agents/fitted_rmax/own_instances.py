"""One action's own instances: growing arrays in scaled units with their bucket index (`buckets.py`).

`ActionInstances.claim` makes room for the next instance in Python; the
compiled `store_instance` scales it, stores it and indexes it (called from
the model's one-call update, `rebuild.update_rows`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.buckets import BUCKET_CELLS, BucketIndex, bucket_insert


class ActionInstances:
    """Growing arrays of one action's instances, in scaled units, with their bucket index."""

    def __init__(self, dims: int) -> None:
        self.n = 0
        self.state = np.zeros((64, dims))
        self.delta = np.zeros((64, dims))
        self.reward = np.zeros(64)
        self.term = np.zeros(64, dtype=np.bool_)
        self.cells = BUCKET_CELLS.get(dims, 4)
        self.index = BucketIndex(dims, self.cells)
        self._arrays: tuple | None = None

    def arrays(self) -> tuple:
        """(states, deltas, rewards, terminated, bucket index arrays, cells, the index's `used`), as the
        kernels read them (`acting.q_all`, `store_instance`); kept until an array grows."""
        index = self.index.arrays()
        if self._arrays is None or self._arrays[4] is not index:
            self._arrays = (
                self.state,
                self.delta,
                self.reward,
                self.term,
                index,
                self.cells,
                self.index.used,
            )
        return self._arrays

    def claim(self) -> int:
        """Make room for one more instance and return its index; `store_instance` fills it in."""
        if self.n == len(self.reward):
            grow = len(self.reward)
            self.state = np.concatenate([self.state, np.zeros_like(self.state[:grow])])
            self.delta = np.concatenate([self.delta, np.zeros_like(self.delta[:grow])])
            self.reward = np.concatenate([self.reward, np.zeros(grow)])
            self.term = np.concatenate([self.term, np.zeros(grow, dtype=np.bool_)])
            self._arrays = None
        self.index.reserve(self.n)
        self.n += 1
        return self.n - 1


@nb.njit(cache=True)
def store_instance(data: tuple, i: int, raw: tuple) -> None:
    """Store instance i, raw = (s, s', low, span, r, terminated) in the task's units, scaled by (x - low)
    / span, and index it; data is `ActionInstances.arrays()` after `claim`."""
    state, next_state, low, span, reward, term = raw
    states, deltas, rewards, terms, index, cells, used = data
    s = (state - low) / span
    states[i] = s
    deltas[i] = (next_state - low) / span - s
    rewards[i], terms[i] = reward, term
    bucket_insert(index, used, states, i, cells)
