"""Model rows: from the included instances of (x, a) to R(x, a) and P(. | x, a) over the grid.

Instance i predicts the **relative effect** `x + (s'_i - s_i)` at x (not
clipped to the ranges; phi^X clamps it to the grid when it interpolates), a
terminated instance sends its probability to `s_term`, and the reward is the
weighted mean of the r_i. Probabilities are the normalized weights.

A row is stored densely over the 3^k stencil of offsets around x (see
`grid.py`), where nearly all its mass lies; corners farther away (a wall
resets the velocity: a jump of up to half the range) go to a short padded
"far" list of (flat index, probability), merged by target. A row whose far
list overflows is reported (the caller raises a clear error).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.agents.averager import weight


@nb.njit(cache=True)
def add_successor(
    row: np.ndarray,
    far_idx: np.ndarray,
    far_p: np.ndarray,
    y: np.ndarray,
    ix: np.ndarray,
    points: np.ndarray,
    strides: np.ndarray,
    p: float,
    lows: np.ndarray,
    fracs: np.ndarray,
) -> bool:
    """Add probability p at successor y (scaled) over its grid corners; False if the far list is full."""
    k = y.shape[0]
    for d in range(k):
        n1 = points[d] - 1
        u = min(max(y[d], 0.0), 1.0) * n1
        lo = min(int(np.floor(u)), n1 - 1)
        lows[d] = lo - ix[d]
        fracs[d] = u - lo
    for c in range(1 << k):
        w = p
        o = 0
        near = True
        flat = 0
        for d in range(k):
            off = lows[d] + ((c >> d) & 1)
            w *= fracs[d] if (c >> d) & 1 else 1.0 - fracs[d]
            near = near and -1 <= off <= 1
            o = o * 3 + off + 1
            flat += (ix[d] + off) * strides[d]
        if w == 0.0:
            continue
        if near:
            row[o] += w
            continue
        j = 0
        while j < far_idx.shape[0] and far_idx[j] >= 0 and far_idx[j] != flat:
            j += 1
        if j == far_idx.shape[0]:
            return False
        far_idx[j] = flat
        far_p[j] += w
    return True


@nb.njit(cache=True)
def with_source(
    g: np.ndarray, total: float, states: np.ndarray, n: int, b2: float, threshold: float, round_size: int
) -> tuple[float, int]:
    """(total weight, source instances used) at the scaled state g (a grid point, or the state acting
    asks at): own weight `total`, then the first of the n source `states`, whole rounds of
    `round_size` at a time, until the threshold is met (none when own data already meet it)."""
    n_src = 0
    if total < threshold:
        for j in range(n):
            d2 = 0.0
            for d in range(g.shape[0]):
                u = g[d] - states[j, d]
                d2 += u * u
            total += weight(np.sqrt(d2), b2)
            n_src = j + 1
            if total >= threshold and (n_src % round_size == 0 or n_src == n):
                break
    return total, n_src


@nb.njit(cache=True)
def build_rows(
    xs: np.ndarray,
    grid: np.ndarray,
    grid_index: np.ndarray,
    points: np.ndarray,
    strides: np.ndarray,
    lst_idx: np.ndarray,
    cnt: np.ndarray,
    wsum: np.ndarray,
    inst_state: np.ndarray,
    inst_delta: np.ndarray,
    inst_reward: np.ndarray,
    inst_term: np.ndarray,
    src: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    b2: float,
    threshold: float,
    max_src: int,
    round_size: int,
    P: np.ndarray,
    far_idx: np.ndarray,
    far_p: np.ndarray,
    pterm: np.ndarray,
    rew: np.ndarray,
    known: np.ndarray,
    nsrc: np.ndarray,
    replan: np.ndarray,
) -> int:
    """Recompute the rows of grid points `xs` for one action; return -1, or an x whose far list overflowed.

    `src` is the cached source instances per grid point (count (N,), states,
    deltas (N, S, k), rewards, terminated (N, S)); a count of 0 means none. They are added
    `round_size` at a time (`Neighbours.round_size`).
    `replan[x]` is set where the row may have changed for planning.
    """
    src_cnt, src_state, src_delta, src_reward, src_term = src
    k = grid.shape[1]
    y = np.empty(k)
    lows = np.empty(k, dtype=np.int64)
    fracs = np.empty(k)
    for t in range(xs.shape[0]):
        x = xs[t]
        was_known = known[x]
        total, n_src = with_source(
            grid[x], wsum[x], src_state[x], min(src_cnt[x], max_src), b2, threshold, round_size
        )
        is_known = total >= threshold
        known[x] = is_known
        replan[x] = was_known or is_known
        nsrc[x] = n_src if is_known else 0
        if not replan[x]:
            continue  # unknown before and after: the row is already all zero
        P[x, :] = 0.0
        far_idx[x, :] = -1
        far_p[x, :] = 0.0
        pterm[x] = 0.0
        rew[x] = 0.0
        if not is_known:
            continue
        r = 0.0
        for j in range(cnt[x] + n_src):
            own = j < cnt[x]
            i = lst_idx[x, j] if own else j - cnt[x]
            s_i = inst_state[i] if own else src_state[x, i]
            delta = inst_delta[i] if own else src_delta[x, i]
            d2 = 0.0
            for d in range(k):
                u = grid[x, d] - s_i[d]
                d2 += u * u
            p = weight(np.sqrt(d2), b2) / total
            r += p * (inst_reward[i] if own else src_reward[x, i])
            if inst_term[i] if own else src_term[x, i]:
                pterm[x] += p
                continue
            for d in range(k):
                y[d] = grid[x, d] + delta[d]
            ok = add_successor(P[x], far_idx[x], far_p[x], y, grid_index[x], points, strides, p, lows, fracs)
            if not ok:
                return x
        rew[x] = r
    return -1
