"""The model at the continuous state the agent acts in (Algorithm 1, line 7): Q(s, a) for every action.

`q_all` answers every action in one compiled call (the per-call cost of
handing arrays to numba is paid once a step, not once per action); `q_at` is
one action, with source instances when the own ones weigh less than the
threshold. Each instance's successor value is interpolated with scratch
allocated once per call (`grid.interpolate_with`), the same arithmetic as
`grid.interpolate`.

The calls from Python (`q_all`, `q_one`) take their named structures as
plain tuples and name them again first thing (`plain.py`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import weight
from pipeline.agents.fitted_rmax.buckets import BucketArrays, bucket_nearest_first
from pipeline.agents.fitted_rmax.grid import interpolate_with, wrap_unit
from pipeline.agents.fitted_rmax.rows import InstanceArrays, distance, with_source


class ActParams(NamedTuple):
    """The averager's and the optimism's parameters, as acting reads them."""

    b2: float
    """b^2 of the Gaussian weight."""
    min_fraction: float
    """An instance adding less than this fraction of the weight so far ends the nearest-first list."""
    min_weight: float
    """Instances weighing less never count."""
    threshold: float
    """Total weight that makes (s, a) known."""
    v_max: float
    """The value of an unknown (s, a)."""
    k_cap: int
    """K: at most this many own instances are included (`FittedRMaxConfig.max_included`)."""
    gamma: float
    """The discount of the successors' values (1: none; times 1 is exact)."""
    period: np.ndarray
    """(k,) scaled period per variable: 1 where it wraps, 0 for a line (`grid.GridArrays.period`)."""


class ActScratch(NamedTuple):
    """The nearest-first buffers and the interpolation's scratch of one call."""

    idx: np.ndarray
    """(K,) included instances, nearest first."""
    dist: np.ndarray
    """(K,) their distances."""
    y: np.ndarray
    """(k,) an instance's predicted successor."""
    lows: np.ndarray
    """(k,) int64 its grid cell's lowest corner."""
    fracs: np.ndarray
    """(k,) its fractions in that cell."""


NO_SOURCE = InstanceArrays(np.zeros((0, 1)), np.zeros((0, 1)), np.zeros(0), np.zeros(0, dtype=np.bool_))
"""The source instances of `q_at` when none are asked for."""


@nb.njit(cache=True)
def q_all(state, low, span, owns, indexes, cells, V, points, strides, params_t, out, short) -> None:
    """Q(s, a) from own instances for every action at the raw state into out[a], and into short[a]
    whether action a's own instances weigh less than the threshold (there the caller may add source
    instances, `q_at`). Writing into the caller's arrays: a returned array costs microseconds.

    owns[a], indexes[a]: action a's `InstanceArrays` and `BucketArrays` as plain tuples, `cells` the
    bucket cells per variable; params_t: an `ActParams` as a plain tuple.
    """
    params = ActParams(*params_t)
    q = scaled_state(state, low, span, params.period)
    scratch = _scratch(q.shape[0], params.k_cap)
    k = q.shape[0]
    empty = InstanceArrays(np.zeros((0, k)), np.zeros((0, k)), np.zeros(0), np.zeros(0, dtype=np.bool_))
    for a in range(len(owns)):
        own, index = InstanceArrays(*owns[a]), BucketArrays(*indexes[a])
        out[a], short[a] = q_at(q, own, index, cells, empty, V, points, strides, params, 0, 1, scratch)


@nb.njit(cache=True)
def scaled_state(state: np.ndarray, low: np.ndarray, span: np.ndarray, period: np.ndarray) -> np.ndarray:
    """The raw state scaled by (s - low) / span, a variable that wraps taken modulo 1."""
    q = (state - low) / span
    for d in range(q.shape[0]):
        if period[d] > 0.0:
            q[d] = wrap_unit(q[d])
    return q


@nb.njit(cache=True)
def _scratch(k: int, k_cap: int) -> ActScratch:
    return ActScratch(
        np.zeros(k_cap, dtype=np.int64), np.full(k_cap, np.inf), np.empty(k), np.empty(k, dtype=np.int64),
        np.empty(k),
    )  # fmt: skip


@nb.njit(cache=True)
def q_one(q, own_t, index_t, cells, src_t, V, points, strides, params_t, max_src, round_size):
    """`q_at` with its own scratch: one action, with the source instances `src_t`; the structures as
    plain tuples (`q_all`)."""
    params = ActParams(*params_t)
    own, index, src = InstanceArrays(*own_t), BucketArrays(*index_t), InstanceArrays(*src_t)
    scratch = _scratch(q.shape[0], params.k_cap)
    return q_at(q, own, index, cells, src, V, points, strides, params, max_src, round_size, scratch)


@nb.njit(cache=True)
def q_at(
    q: np.ndarray, own: InstanceArrays, index: BucketArrays, cells: int, src: InstanceArrays, V: np.ndarray,
    points: np.ndarray, strides: np.ndarray, params: ActParams, max_src: int, round_size: int,
    scratch: ActScratch,
) -> tuple[float, bool]:  # fmt: skip
    """Q(s, a) at the scaled continuous state q from own instances (and source ones below threshold).

    own, index: action a's instances and their bucket index (`cells` per variable); src: at most
    `max_src` source instances, added `round_size` at a time; scratch from `_scratch`. Returns (Q,
    whether the own instances alone weigh less than the threshold).
    """
    idx, dist, y = scratch.idx, scratch.dist, scratch.y
    b2, threshold = params.b2, params.threshold
    idx[:] = 0
    dist[:] = np.inf
    period = params.period
    inc, total = bucket_nearest_first(
        q, own.state, index, cells, b2, params.min_fraction, params.min_weight, idx, dist, period
    )
    short = total < threshold
    n_given = src.state.shape[0]
    total, n_src = with_source(
        q, total, src.state, np.arange(n_given), min(n_given, max_src), b2, threshold, round_size, period
    )
    if total < threshold:
        return params.v_max, short
    value = 0.0
    for j in range(inc + n_src):
        is_own = j < inc
        i = idx[j] if is_own else j - inc
        p = (weight(dist[j], b2) if is_own else weight(distance(src.state[i], q, period), b2)) / total
        value += p * (own.reward[i] if is_own else src.reward[i])
        if not (own.term[i] if is_own else src.term[i]):
            for d in range(q.shape[0]):
                y[d] = q[d] + (own.delta[i, d] if is_own else src.delta[i, d])
            value += (
                p
                * params.gamma
                * interpolate_with(V, y, points, strides, scratch.lows, scratch.fracs, period)
            )
    return value, short
