"""The model at the continuous state the agent acts in (Algorithm 1, line 7): Q(s, a) for every action.

`q_all` answers every action in one compiled call (the per-call cost of
handing arrays to numba is paid once a step, not once per action); `q_at` is
one action, with source instances when the own ones weigh less than the
threshold. Each instance's successor value is interpolated with scratch
allocated once per call (`grid.interpolate_with`), the same arithmetic as
`grid.interpolate`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import weight
from pipeline.agents.fitted_rmax.buckets import bucket_nearest_first
from pipeline.agents.fitted_rmax.grid import interpolate_with
from pipeline.agents.fitted_rmax.rows import with_source

NO_SOURCE = (np.zeros((0, 1)), np.zeros((0, 1)), np.zeros(0), np.zeros(0, dtype=np.bool_))
"""The source instances of `q_at` when none are asked for."""


@nb.njit(cache=True)
def q_all(state, low, span, datas, V, points, strides, params, k_cap, out, short) -> None:
    """Q(s, a) from own instances for every action at the raw state into out[a], and into short[a]
    whether action a's own instances weigh less than the threshold (there the caller may add source
    instances, `q_at`). Writing into the caller's arrays: a returned array costs microseconds.

    datas[a] = action a's `ActionInstances.arrays()`; params as `q_at`'s.
    """
    q = (state - low) / span
    scratch = _scratch(q.shape[0], k_cap)
    empty = (np.zeros((0, q.shape[0])), np.zeros((0, q.shape[0])), np.zeros(0), np.zeros(0, dtype=np.bool_))
    for a in range(len(datas)):
        out[a], short[a] = q_at(q, datas[a], empty, V, points, strides, params, (0, 1), scratch)


@nb.njit(cache=True)
def _scratch(k: int, k_cap: int):
    """(idx, dist, y, lows, fracs): the nearest-first buffers and the interpolation's scratch."""
    return (
        np.zeros(k_cap, dtype=np.int64), np.full(k_cap, np.inf), np.empty(k), np.empty(k, dtype=np.int64),
        np.empty(k),
    )  # fmt: skip


@nb.njit(cache=True)
def q_one(q, data, src, V, points, strides, params, cap, k_cap):
    """`q_at` with its own scratch: one action, with the source instances `src`."""
    return q_at(q, data, src, V, points, strides, params, cap, _scratch(q.shape[0], k_cap))


@nb.njit(cache=True)
def q_at(q, data, src, V, points, strides, params, cap, scratch):
    """Q(s, a) at the scaled continuous state q from own instances (and source ones below threshold).

    data = `ActionInstances.arrays()` (states, deltas, rewards, terminated, bucket index, cells, ...);
    params = (b^2, min_fraction, min_weight, threshold, V_max); cap = (at most this many source
    instances, added this many at a time); scratch from `_scratch`. Returns (Q, whether the own
    instances alone weigh less than the threshold).
    """
    max_src, round_size = cap
    states, deltas, rewards, terms, index, cells, _used = data
    b2, min_fraction, min_weight, threshold, v_max = params
    idx, dist, y, lows, fracs = scratch
    idx[:] = 0
    dist[:] = np.inf
    inc, total = bucket_nearest_first(q, states, index, cells, b2, min_fraction, min_weight, idx, dist)
    s_state, s_delta, s_reward, s_term = src
    short = total < threshold
    n_given = s_state.shape[0]
    total, n_src = with_source(
        q, total, s_state, np.arange(n_given), min(n_given, max_src), b2, threshold, round_size
    )
    if total < threshold:
        return v_max, short
    value = 0.0
    for j in range(inc + n_src):
        own = j < inc
        i = idx[j] if own else j - inc
        p = (weight(dist[j], b2) if own else weight(np.sqrt(np.sum((s_state[i] - q) ** 2)), b2)) / total
        value += p * (rewards[i] if own else s_reward[i])
        if not (terms[i] if own else s_term[i]):
            for d in range(q.shape[0]):
                y[d] = q[d] + (deltas[i, d] if own else s_delta[i, d])
            value += p * interpolate_with(V, y, points, strides, lows, fracs)
    return value, short
