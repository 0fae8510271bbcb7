"""The instance averager phi^S: which instances of action a count at a state, and how much.

An instance (s_i, a, r_i, s'_i) weighs `w_i = exp(-(|x - s_i| / b)^2)` at x
(Euclidean in scaled units; in a variable that wraps, the difference is taken
the shorter way round, `wrapped`). Instances are taken nearest first (ties by
arrival order); the first one that adds less than `min_fraction` of the
cumulative weight so far ends the list (the original code: `sum == 0 or
w / sum >= min_fraction`), and instances below `min_weight` never count.

Incremental form (what makes learning fast): a new instance changes the
list of x only if it is closer than the last included instance or its weight
passes the cutoff against the whole current sum; it is then inserted and the
list re-cut. Instances excluded before stay excluded (sums only grow), so
the lists of every grid point can be kept exactly, capacity
`floor(1 / min_fraction) + 2`, without ever looking at the other instances.

A grid point's list is allocated only once an instance reaches it (as the
original C++ code creates grid points only where needed): `Lists.slot[x]`
is its row in a pool that grows on demand, -1 while no instance reaches x.
With a `min_weight` an instance reaches only the points within
`b sqrt(ln(1 / min_weight))`, a few thousand of the `original` preset's
83,521 on mc3d.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np


class Lists(NamedTuple):
    """One action's nearest-first lists of the grid points, in extents of one heap where instances
    reach (a list holds at most K; most hold far fewer: on `original`, 13 of 102 on average)."""

    slot: np.ndarray
    """(N,) where x's list begins in `idx` and `dist`, -1 while no instance reaches x."""
    cap: np.ndarray
    """(N,) its extent's length (at most K); a list that outgrows it moves to the heap's end."""
    idx: np.ndarray
    """(H,) instance indices, nearest first."""
    dist: np.ndarray
    """(H,) their distances."""
    cnt: np.ndarray
    """(N,) how many are included."""
    wsum: np.ndarray
    """(N,) their total weight."""
    reach2: np.ndarray
    """(N,) -b^2 ln(min_fraction * wsum): within this squared distance a new instance passes on weight."""
    used: np.ndarray
    """(1,) the heap's end."""
    k: int
    """K: a list's capacity (`FittedRMaxConfig.max_included`)."""


@nb.njit(cache=True)
def extent_for(entries: int) -> int:
    """The extent of a heap (rows, predecessor lists, nearest-first lists) that `entries` entries get:
    room for half as many again."""
    return entries + entries // 2 + 2 if entries > 0 else 0


def heap_size(live: int, need: int) -> int:
    """The length of a heap regrown for `live` entries in extents and `need` more (rows, predecessor
    lists, nearest-first lists): twice that, so that regrowing is rare, and at least 64."""
    return max(2 * (live + need), 64)


def heap_room(k: int, points: int) -> int:
    """Free heap entries that one instance reaching `points` grid points may need (each list moved)."""
    return k * points


@nb.njit(cache=True)
def repack_lists(lists: Lists, idx: np.ndarray, dist: np.ndarray) -> int:
    """Copy every list's included entries into the new heap arrays in state order, keeping each
    extent's length; the new end. (Entries past `cnt` are always written before they are read.)"""
    end = 0
    for x in range(lists.slot.shape[0]):
        old = lists.slot[x]
        if old < 0:
            continue
        for j in range(lists.cnt[x]):
            idx[end + j], dist[end + j] = lists.idx[old + j], lists.dist[old + j]
        lists.slot[x] = end
        end += lists.cap[x]
    return end


def reach_bound(points: np.ndarray, b2: float, min_weight: float, period: np.ndarray | None = None) -> int:
    """At most how many grid points one instance reaches: those within the `min_weight` radius
    (a box bound per variable; a variable that wraps has `points` cells, not `points - 1`), or all of
    them without a `min_weight`."""
    total = int(np.prod(points))
    if min_weight <= 0.0:
        return total
    r = math.sqrt(b2 * math.log(1.0 / min_weight))
    wraps = [False] * len(points) if period is None else [bool(t > 0) for t in period]
    per_axis = [
        min(int(p), math.floor(2.0 * r * (int(p) - (not w))) + 2) for p, w in zip(points, wraps, strict=True)
    ]
    return min(total, math.prod(per_axis))


@nb.njit(cache=True)
def wrapped(u: float, period: float) -> float:
    """A difference u in a scaled variable of that period the shorter way round, into [-period/2,
    period/2] (0: a line, u as it is)."""
    if period > 0.0:
        return u - period * np.floor(u / period + 0.5)
    return u


@nb.njit(cache=True)
def weight(d: float, b2: float) -> float:
    return np.exp(-d * d / b2)


@nb.njit(cache=True)
def cutoff(dist: np.ndarray, count: int, b2: float, min_fraction: float) -> tuple[int, float]:
    """How many of the nearest-first `dist[:count]` are included, and their total weight."""
    total = 0.0
    for k in range(count):
        w = weight(dist[k], b2)
        if total == 0.0 or w >= min_fraction * total:
            total += w
        else:
            return k, total
    return count, total


@nb.njit(cache=True)
def _move(lists: Lists, x: int, cap: int) -> int:
    """Give x's list a new extent of `cap` entries at the heap's end (copying what it holds); its start."""
    old, new = lists.slot[x], lists.used[0]
    if old >= 0:
        for j in range(lists.cnt[x]):
            lists.idx[new + j], lists.dist[new + j] = lists.idx[old + j], lists.dist[old + j]
    lists.slot[x], lists.cap[x] = new, cap
    lists.used[0] = new + cap
    return new


@nb.njit(cache=True)
def insert_instance(
    grid: np.ndarray,
    s: np.ndarray,
    inst: int,
    b2: float,
    min_fraction: float,
    min_weight: float,
    lists: Lists,
    changed: np.ndarray,
    period: np.ndarray,
) -> int:
    """Offer instance `inst` at scaled state `s` to the lists of every grid point; return how many changed.

    `lists.reach2` is a prefilter that spares most exponentials (the exact test follows). A point
    reached for the first time, or whose list outgrows its extent, takes a new extent at the heap's
    end: the caller leaves `heap_room` for `reach_bound` points free. The changed grid indices are
    written to `changed[:n]`.
    """
    cnt, wsum, reach2 = lists.cnt, lists.wsum, lists.reach2
    n_grid, k_cap = grid.shape[0], lists.k
    dims = s.shape[0]
    n_changed = 0
    wraps = period.any()  # hoisted: a task without a wrapping variable runs the plain loop
    for x in range(n_grid):
        d2 = 0.0
        for j in range(dims):
            t = wrapped(grid[x, j] - s[j], period[j]) if wraps else grid[x, j] - s[j]
            d2 += t * t
        c0 = cnt[x]
        row = lists.slot[x]
        if c0 > 0 and d2 > reach2[x] * (1.0 + 1e-9) and d2 >= lists.dist[row + c0 - 1] ** 2:
            continue
        d = np.sqrt(d2)
        w = weight(d, b2)
        if w < min_weight or (w == 0.0 and cnt[x] > 0):
            continue
        c = cnt[x]
        if not (c == 0 or d < lists.dist[row + c - 1] or w >= min_fraction * wsum[x]):
            continue
        if row < 0 or min(c + 1, k_cap) > lists.cap[x]:
            row = _move(lists, x, min(extent_for(min(c + 1, k_cap)), k_cap))
        lst_idx, lst_dist = lists.idx[row : row + lists.cap[x]], lists.dist[row : row + lists.cap[x]]
        pos = c
        while pos > 0 and lst_dist[pos - 1] > d:
            pos -= 1
        last = min(c, k_cap - 1)
        for k in range(last, pos, -1):
            lst_idx[k] = lst_idx[k - 1]
            lst_dist[k] = lst_dist[k - 1]
        lst_idx[pos] = inst
        lst_dist[pos] = d
        included, total = cutoff(lst_dist, min(c + 1, k_cap), b2, min_fraction)
        cnt[x] = included
        wsum[x] = total
        reach2[x] = -b2 * np.log(min_fraction * total) if total > 0 else np.inf
        changed[n_changed] = x
        n_changed += 1
    return n_changed


@nb.njit(cache=True)
def nearest_first(
    q: np.ndarray,
    states: np.ndarray,
    n: int,
    b2: float,
    min_fraction: float,
    min_weight: float,
    out_idx: np.ndarray,
    out_dist: np.ndarray,
    period: np.ndarray,
) -> tuple[int, float]:
    """Brute force over `states[:n]`: the included instances at q, nearest first, and their total weight.

    Keeps the K = len(out_idx) nearest (ties by index) and applies the cutoff.
    """
    k_cap = out_idx.shape[0]
    dims = q.shape[0]
    m = 0
    for i in range(n):
        d2 = 0.0
        for j in range(dims):
            t = wrapped(states[i, j] - q[j], period[j])
            d2 += t * t
        d = np.sqrt(d2)
        if m == k_cap and d >= out_dist[m - 1]:
            continue
        if weight(d, b2) < min_weight:
            continue
        pos = m if m < k_cap else k_cap - 1
        while pos > 0 and out_dist[pos - 1] > d:
            pos -= 1
        last = m if m < k_cap else k_cap - 1
        for k in range(last, pos, -1):
            out_idx[k] = out_idx[k - 1]
            out_dist[k] = out_dist[k - 1]
        out_idx[pos] = i
        out_dist[pos] = d
        if m < k_cap:
            m += 1
    return cutoff(out_dist, m, b2, min_fraction)
