"""One action's own instances: growing arrays in scaled units with their bucket index (`buckets.py`).

`ActionInstances.claim` makes room for the next instance in Python; the
compiled `store_instance` scales it, stores it and indexes it (called from
the model's one-call update, `rebuild.update_rows`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import wrapped
from pipeline.agents.fitted_rmax.buckets import BUCKET_CELLS, BucketArrays, BucketIndex, bucket_insert
from pipeline.agents.fitted_rmax.grid import wrap_unit
from pipeline.agents.fitted_rmax.rows import InstanceArrays


class Observed(NamedTuple):
    """One observed transition in the task's units, as `store_instance` takes it."""

    state: np.ndarray
    """(k,) s."""
    next_state: np.ndarray
    """(k,) s'."""
    reward: float
    """r."""
    terminated: bool
    """Whether the episode terminated at s'."""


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
        self._instances: InstanceArrays | None = None
        self.generation = 0
        """Counts the times an array (own or the index's) was replaced by a larger one."""

    def instances(self) -> InstanceArrays:
        """The instances' arrays as the kernels read them (`acting.q_at`, `store_instance`), the first
        `n` in use; a new `InstanceArrays` only after they grew."""
        if self._instances is None:
            self._instances = InstanceArrays(
                state=self.state, delta=self.delta, reward=self.reward, term=self.term
            )
        return self._instances

    def claim(self) -> int:
        """Make room for one more instance and return its index; `store_instance` fills it in."""
        if self.n == len(self.reward):
            grow = len(self.reward)
            self.state = np.concatenate([self.state, np.zeros_like(self.state[:grow])])
            self.delta = np.concatenate([self.delta, np.zeros_like(self.delta[:grow])])
            self.reward = np.concatenate([self.reward, np.zeros(grow)])
            self.term = np.concatenate([self.term, np.zeros(grow, dtype=np.bool_)])
            self._instances = None
            self.generation += 1
        if self.index.reserve(self.n):
            self.generation += 1
        self.n += 1
        return self.n - 1


@nb.njit(cache=True)
def store_instance(
    own: InstanceArrays, index: BucketArrays, cells: int, i: int, obs: Observed, low: np.ndarray,
    span: np.ndarray, period: np.ndarray,
) -> None:  # fmt: skip
    """Store instance i, observed in the task's units, scaled by (x - low) / span, and index it: own and
    index are `ActionInstances.instances()` and its index's arrays after `claim` (`cells` per variable).

    In a variable that wraps (`period[d] = 1`) the state is kept modulo 1 and the effect s' - s is the
    shorter way round (a step across the seam is a small one)."""
    s = (obs.state - low) / span
    own.delta[i] = (obs.next_state - low) / span - s
    for d in range(s.shape[0]):
        if period[d] > 0.0:
            s[d] = wrap_unit(s[d])
            own.delta[i, d] = wrapped(own.delta[i, d], period[d])
    own.state[i] = s
    own.reward[i], own.term[i] = obs.reward, obs.terminated
    bucket_insert(index, own.state, i, cells)
