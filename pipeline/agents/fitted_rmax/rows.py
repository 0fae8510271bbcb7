"""Model rows: from the included instances of (x, a) to R(x, a) and P(. | x, a) over the grid.

Instance i predicts the **relative effect** `x + (s'_i - s_i)` at x (not
clipped to the ranges; phi^X clamps it to the grid when it interpolates), a
terminated instance sends its probability to `s_term`, and the reward is the
weighted mean of the r_i. Probabilities are the normalized weights.

The discount gamma is folded into the rows: a successor's probability is
stored times gamma, so that every backup downstream (`planner.py`, `jumps.py`)
computes `R + gamma sum_y P(y) V(y)` without knowing gamma. The mass missing
from a row is then terminal mass plus `1 - gamma` (worth 0 alike), the
discounted MDP as an undiscounted one that ends with probability 1 - gamma per
step. At gamma = 1 the product is exact: the rows are bit for bit those of
undiscounted planning.

A row is stored densely over the 3^k stencil of offsets around x (see
`grid.py`), where nearly all its mass lies; corners farther away (a wall
resets the velocity: a jump of up to half the range) go to a short padded
"far" list of (flat index, probability), merged by target. A row whose far
list overflows is reported (the caller widens the far lists and repeats the call).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import Lists, weight, wrapped
from pipeline.agents.fitted_rmax.grid import GridArrays, cell_in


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
    period: np.ndarray,
) -> bool:
    """Add probability p at successor y (scaled) over its grid corners; False if the far list is full.

    In a variable that wraps, y is taken modulo 1 and a corner's offset from x is the shorter way
    round the circle (`grid.py`)."""
    k = y.shape[0]
    wraps = period.any()  # hoisted: a task without a wrapping variable runs the plain loops
    for d in range(k):
        lo, frac = cell_in(y[d], points[d], period[d])
        lows[d] = lo - ix[d]
        fracs[d] = frac
    for c in range(1 << k):
        w = p
        o = 0
        near = True
        flat = 0
        for d in range(k):
            off = lows[d] + ((c >> d) & 1)
            w *= fracs[d] if (c >> d) & 1 else 1.0 - fracs[d]
            if wraps and period[d] > 0.0:
                n = points[d]
                at = (ix[d] + off) % n  # the corner's value, 0 past the last
                off = at - ix[d]
                off = off - n if 2 * off > n else (off + n if 2 * off < -n else off)
                flat += at * strides[d]
            else:
                flat += (ix[d] + off) * strides[d]
            near = near and -1 <= off <= 1
            o = o * 3 + off + 1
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
def distance(g: np.ndarray, s: np.ndarray, period: np.ndarray) -> float:
    """|g - s| (Euclidean, the shorter way round where a variable wraps), summed in variable order."""
    d2 = 0.0
    for d in range(g.shape[0]):
        u = wrapped(g[d] - s[d], period[d])
        d2 += u * u
    return np.sqrt(d2)


@nb.njit(cache=True)
def with_source(
    g: np.ndarray,
    total: float,
    states: np.ndarray,
    pick: np.ndarray,
    n: int,
    b2: float,
    threshold: float,
    round_size: int,
    period: np.ndarray,
) -> tuple[float, int]:
    """(total weight, source instances used) at the scaled state g (a grid point, or the state acting
    asks at): own weight `total`, then the first of the n source states `states[pick[j]]`, whole rounds
    of `round_size` at a time, until the threshold is met (none when own data already meet it)."""
    n_src = 0
    if total < threshold:
        for j in range(n):
            total += weight(distance(g, states[pick[j]], period), b2)
            n_src = j + 1
            if total >= threshold and (n_src % round_size == 0 or n_src == n):
                break
    return total, n_src


class InstanceArrays(NamedTuple):
    """Scaled instances (n, ...): one action's own, or the model's pool of source instances."""

    state: np.ndarray
    """(n, k) s."""
    delta: np.ndarray
    """(n, k) s' - s."""
    reward: np.ndarray
    """(n,) r."""
    term: np.ndarray
    """(n,) bool: the episode terminated."""


class SourceRows(NamedTuple):
    """Which source instances each row (a, x) fetched, into the pool of source instances (`SourcePool`)."""

    cnt: np.ndarray
    """(A, N) how many row (a, x) fetched, -1: not asked yet (0 without a source)."""
    idx: np.ndarray
    """(A, N, S) int32 their places in the pool, in the source's order."""
    round: np.ndarray
    """(A,) per action the source's `Neighbours.round_size`: instances are added this many at a time."""


class RowParams(NamedTuple):
    b2: float
    """b^2 of the Gaussian weight."""
    threshold: float
    """Total weight that makes (x, a) known."""
    max_src: int
    """At most this many source instances per row."""
    round_size: int
    """Source instances are added this many at a time (`Neighbours.round_size`)."""
    gamma: float
    """The discount, folded into the successors' probabilities (1: none)."""


class Stencil(NamedTuple):
    """Rows being rebuilt, densely: entry t is the row of `xs[t]` (scratch between `build_rows` and
    `compact.compact_rows`; the compact rows are what the model keeps)."""

    P: np.ndarray
    """(T, 3^k) probability at each stencil offset around x."""
    far_idx: np.ndarray
    """(T, F) flat index of successors beyond the stencil, -1 past the last."""
    far_p: np.ndarray
    """(T, F) their probabilities."""


class RowStats(NamedTuple):
    """The rows' figures per grid point: (A, N) as the model keeps them, (N,) for one action
    (`action_stats`)."""

    pterm: np.ndarray
    """(A, N) terminal mass."""
    rew: np.ndarray
    """(A, N) R(x, a)."""
    known: np.ndarray
    """(A, N) bool: total weight >= threshold."""
    nsrc: np.ndarray
    """(A, N) source instances in the row."""


@nb.njit(cache=True)
def action_stats(stats: RowStats, a: int) -> RowStats:
    """Action a's figures: each table's row a."""
    return RowStats(stats.pterm[a], stats.rew[a], stats.known[a], stats.nsrc[a])


@nb.njit(cache=True)
def build_rows(
    xs: np.ndarray,
    grid: GridArrays,
    lists: Lists,
    own: InstanceArrays,
    src_cnt: np.ndarray,
    src_idx: np.ndarray,
    src: InstanceArrays,
    params: RowParams,
    out: Stencil,
    stats: RowStats,
    replan: np.ndarray,
) -> int:
    """Recompute the rows of grid points `xs` for one action into `out` (entry t: `xs[t]`) and `stats`;
    return -1, or an x whose far list overflowed.

    The source instances fetched for grid point x are `src_cnt[x]` (0: none) entries of the pool `src`,
    rows `src_idx[x, :src_cnt[x]]` in the source's order (points share most of theirs); they are
    added `params.round_size` at a time. `replan[x]` is set where the row may have changed for planning
    (the caller clears it for xs before the first call, not before a repeated one).
    """
    k = grid.states.shape[1]
    y = np.empty(k)
    lows = np.empty(k, dtype=np.int64)
    fracs = np.empty(k)
    for t in range(xs.shape[0]):
        x = xs[t]
        g = grid.states[x]
        out.P[t, :] = 0.0
        out.far_idx[t, :] = -1
        out.far_p[t, :] = 0.0
        was_known = stats.known[x]
        total, n_src = with_source(
            g, lists.wsum[x], src.state, src_idx[x], min(src_cnt[x], params.max_src), params.b2,
            params.threshold, params.round_size, grid.period,
        )  # fmt: skip
        is_known = total >= params.threshold
        stats.known[x] = is_known
        # Or-ed in: a call repeated after a far list overflowed reads `known` as the first call left it.
        replan[x] = replan[x] or was_known or is_known
        stats.nsrc[x] = n_src if is_known else 0
        if not replan[x]:
            continue  # unknown before and after: the row is still all zero
        stats.pterm[x] = 0.0
        stats.rew[x] = 0.0
        if not is_known:
            continue
        r = 0.0
        cnt, row = lists.cnt[x], lists.slot[x]
        for j in range(cnt + n_src):
            own_j = j < cnt
            i = lists.idx[row + j] if own_j else src_idx[x, j - cnt]
            delta = own.delta[i] if own_j else src.delta[i]
            # An own instance's distance is the list's (`insert_instance` computed it the same way).
            p = (
                weight(lists.dist[row + j] if own_j else distance(g, src.state[i], grid.period), params.b2)
                / total
            )
            r += p * (own.reward[i] if own_j else src.reward[i])
            if own.term[i] if own_j else src.term[i]:
                stats.pterm[x] += p
                continue
            for d in range(k):
                y[d] = g[d] + delta[d]
            ok = add_successor(
                out.P[t], out.far_idx[t], out.far_p[t], y, grid.coords[x], grid.points, grid.strides,
                p * params.gamma, lows, fracs, grid.period,
            )  # fmt: skip
            if not ok:
                return x
        stats.rew[x] = r
    return -1
