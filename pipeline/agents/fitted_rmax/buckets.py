"""A uniform bucket index of one action's instances, for the exact nearest-first query at a continuous state.

Acting needs phi^S at the actual state s (Algorithm 1, line 7), i.e. the
included instances among all of D^a; a brute-force scan costs O(|D^a|) per
action and step. The included instances lie within a known radius: instance
j passes the cutoff only if `w_j >= min_fraction * w_1`, i.e.
`d_j^2 <= d_1^2 + b^2 ln(1 / min_fraction)` (d_1 the nearest distance), and
never beyond `b sqrt(ln(1 / min_weight))`. The query visits cells ring by
ring (Chebyshev distance in cells) and stops once the ring's lower distance
bound exceeds that radius or the K-th best so far. Ties are broken by
instance index, exactly as the brute force does.

Cells: `m` per variable over [0, 1] (states outside are clamped to the edge
cells); each cell is an append-only linked list (`head`, `next`). A cell
that fills up with `SPLIT` instances (late in a run, along the path the
agent keeps taking) is split into `SUB` sub-cells per variable, each its own
list, so that a query scans only the sub-cells within its radius. The answer
does not depend on which list an instance sits in: the top-K buffer
(`topk.py`) orders by (distance, index) whatever the order it is offered in.

The kernels take the index as `BucketArrays`, which `BucketIndex` owns and
grows.

A variable that wraps (`period[d] = 1`, its states kept in [0, 1)) is a
circle of m cells: the rings visit each of its cells once (offsets from
-(m // 2) to (m - 1) // 2, taken modulo m), distances go the shorter way
round, and the bounds that skip cells and sub-cells are the circle's gaps
(the box of sub-cells is the whole cell: a looser bound, never a wrong one).
Where no variable wraps the arithmetic is as it was.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from pipeline.agents.fitted_rmax.averager import cutoff, wrapped
from pipeline.agents.fitted_rmax.topk import offer, sort_ascending


class BucketArrays(NamedTuple):
    """One action's bucket index as the kernels read it (`BucketIndex.arrays()`)."""

    head: np.ndarray
    """(m^k,) the first instance of each cell's list, -1: empty (or split)."""
    next: np.ndarray
    """(capacity,) the instance after each one in its list, -1: the last."""
    counts: np.ndarray
    """(m^k,) instances in each cell."""
    sub_of: np.ndarray
    """(m^k,) the `sub_head` slot of a split cell, -1: not split."""
    sub_head: np.ndarray
    """(slots, SUB^k) the first instance of each sub-cell's list of a split cell."""
    used: np.ndarray
    """(1,) `sub_head` slots in use: the cells split so far (the owner keeps one free)."""


@nb.njit(cache=True)
def cell_of(s: np.ndarray, m: int) -> int:
    c = 0
    for d in range(s.shape[0]):
        i = min(max(int(s[d] * m), 0), m - 1)
        c = c * m + i
    return c


SUB = 4
"""Sub-cells per variable of a split cell."""
SPLIT = 512
"""A cell is split once it holds this many instances."""


@nb.njit(cache=True)
def sub_of_state(s: np.ndarray, m: int) -> int:
    """Which of its cell's SUB^k sub-cells the scaled state s falls in (clamped like `cell_of`)."""
    u = 0
    for d in range(s.shape[0]):
        t = s[d] * m
        cd = min(max(int(t), 0), m - 1)
        v = min(max(int((t - cd) * SUB), 0), SUB - 1)
        u = u * SUB + v
    return u


@nb.njit(cache=True)
def bucket_add(index: BucketArrays, s: np.ndarray, i: int, m: int) -> int:
    """Add instance i at scaled state s (next must have room for index i).

    Returns the cell if it has just reached SPLIT instances and is not split yet (the owner then
    makes room in sub_head and calls `split_cell`), else -1.
    """
    c = cell_of(s, m)
    k = index.sub_of[c]
    if k < 0:
        index.next[i] = index.head[c]
        index.head[c] = i
    else:
        u = sub_of_state(s, m)
        index.next[i] = index.sub_head[k, u]
        index.sub_head[k, u] = i
    index.counts[c] += 1
    return c if k < 0 and index.counts[c] >= SPLIT else -1


@nb.njit(cache=True)
def split_cell(index: BucketArrays, states: np.ndarray, c: int, slot: int, m: int) -> None:
    """Move cell c's list into the sub-cell lists of sub_head[slot]."""
    nxt, sub_head = index.next, index.sub_head
    i = index.head[c]
    while i >= 0:
        after = nxt[i]
        u = sub_of_state(states[i], m)
        nxt[i] = sub_head[slot, u]
        sub_head[slot, u] = i
        i = after
    index.head[c] = -1
    index.sub_of[c] = slot


@nb.njit(cache=True)
def bucket_insert(index: BucketArrays, states: np.ndarray, i: int, m: int) -> None:
    """Add instance i (its scaled state is states[i]) and split its cell if it just filled up (into the
    free `sub_head` slot the owner leaves, `BucketIndex.reserve`)."""
    c = bucket_add(index, states[i], i, m)
    if c >= 0:
        split_cell(index, states, c, index.used[0], m)
        index.used[0] += 1


class BucketIndex:
    """One action's bucket index: the arrays the kernels take, grown here as instances arrive."""

    def __init__(self, dims: int, m: int, capacity: int = 64) -> None:
        self.m = m
        self.used = np.zeros(1, dtype=np.int64)  # sub_head slots in use: the cells split so far
        self.head = np.full(m**dims, -1, dtype=np.int64)
        self.next = np.full(capacity, -1, dtype=np.int64)
        self.count = np.zeros(m**dims, dtype=np.int64)
        self.sub_of = np.full(m**dims, -1, dtype=np.int64)
        self.sub_head = np.full((4, SUB**dims), -1, dtype=np.int64)
        self._arrays = self._named()

    def arrays(self) -> BucketArrays:
        """The index's arrays: a new `BucketArrays` only after one of them grew."""
        if self._arrays.next is not self.next or self._arrays.sub_head is not self.sub_head:
            self._arrays = self._named()
        return self._arrays

    def _named(self) -> BucketArrays:
        return BucketArrays(
            head=self.head, next=self.next, counts=self.count, sub_of=self.sub_of, sub_head=self.sub_head,
            used=self.used,
        )  # fmt: skip

    @property
    def splits(self) -> int:
        """Cells split into sub-cells so far."""
        return int(self.used[0])

    def reserve(self, i: int) -> bool:
        """Make room to index instance i (and to split the cell it fills up); whether an array grew."""
        grew = False
        if i >= len(self.next):
            grow = max(i + 1, 2 * len(self.next)) - len(self.next)
            self.next = np.concatenate([self.next, np.full(grow, -1, dtype=np.int64)])
            grew = True
        if self.used[0] == len(self.sub_head):
            self.sub_head = np.concatenate([self.sub_head, np.full_like(self.sub_head, -1)])
            grew = True
        return grew

    def add(self, states: np.ndarray, i: int) -> None:
        """Index instance i, whose scaled state is states[i]."""
        self.reserve(i)
        bucket_insert(self.arrays(), states, i, self.m)

    @classmethod
    def of(cls, states: np.ndarray, n: int, m: int) -> BucketIndex:
        """The index of states[:n], added in order."""
        index = cls(states.shape[1], m, max(64, len(states)))
        for i in range(n):
            index.add(states, i)
        return index


class WeightFloor(NamedTuple):
    """`min_weight` and its log, as the scan tests an instance's weight."""

    weight: float
    """Instances weighing less never count."""
    log: float
    """Its log (-inf for 0)."""


@nb.njit(cache=True)
def _radius(nearest: float, out_dist: np.ndarray, count: int, spread: float, max_d: float) -> float:
    """How far an instance can lie and still be included, given the `count` found so far (the heap
    of `topk.py`, its farthest first) and the nearest of them."""
    if count == 0:
        return max_d
    radius = min(np.sqrt(nearest**2 + spread), max_d)
    if count == out_dist.shape[0]:
        radius = min(radius, out_dist[0])
    return radius


@nb.njit(cache=True)
def _reach(radius: float) -> float:
    """The radius with a margin far above rounding: what lies beyond it can never be included."""
    return radius * (1.0 + 1e-9) + 1e-12


@nb.njit(cache=True)
def _circle_gap(q: float, lo: float, width: float) -> float:
    """Distance round the unit circle from q to the arc [lo, lo + width]."""
    return max(abs(wrapped(q - (lo + 0.5 * width), 1.0)) - 0.5 * width, 0.0)


@nb.njit(cache=True)
def _cell_gap2(q: np.ndarray, qc: np.ndarray, off: np.ndarray, m: int, h: float, period: np.ndarray) -> float:
    """Squared distance from q to the cell at offset `off` from q's cell (edge cells reach to infinity)."""
    g2 = 0.0
    for d in range(q.shape[0]):
        cd = qc[d] + off[d]
        gap = 0.0
        if period[d] > 0.0:
            gap = _circle_gap(q[d], (cd % m) * h, h)
        elif off[d] > 0:
            gap = cd * h - q[d]
        elif off[d] < 0 and cd < m - 1:
            gap = q[d] - (cd + 1) * h
        if gap > 0.0:
            g2 += gap * gap
    return g2


@nb.njit(cache=True)
def _scan(
    i: int, q: np.ndarray, states: np.ndarray, nxt: np.ndarray, b2: float, floor: WeightFloor,
    out_idx: np.ndarray, out_dist: np.ndarray, count: int, reach: float, nearest: float, period: np.ndarray,
) -> tuple[int, float, float]:  # fmt: skip
    """Offer every instance of the list starting at i that lies within `reach` and weighs at least
    min_weight; returns (count, reach, the nearest distance offered so far).

    The weight test `exp(-d^2 / b^2) >= min_weight` is decided on the exponent where it lies more than
    1e-9 from log(min_weight), far beyond the rounding of exp and log, and computed only between.
    """
    k = q.shape[0]
    min_weight, log_w = floor.weight, floor.log
    wraps = period.any()  # hoisted: a task without a wrapping variable runs the plain loop
    while i >= 0:
        d2 = 0.0
        for d in range(k):
            diff = wrapped(states[i, d] - q[d], period[d]) if wraps else states[i, d] - q[d]
            d2 += diff * diff
        if d2 > reach * reach:
            i = nxt[i]
            continue
        e = -d2 / b2
        if e >= log_w + 1e-9 or (e > log_w - 1e-9 and np.exp(e) >= min_weight):
            dist = np.sqrt(d2)
            nearest = min(nearest, dist)
            count = offer(i, dist, out_idx, out_dist, count)
            if count == out_idx.shape[0]:
                reach = min(reach, _reach(out_dist[0]))
        i = nxt[i]
    return count, reach, nearest


@nb.njit(cache=True)
def _sub_gap2(q: np.ndarray, qc: np.ndarray, off: np.ndarray, u: int, m: int, period: np.ndarray) -> float:
    """Squared distance from q to sub-cell u of the cell at offset `off` (edge ones reach to infinity)."""
    k = q.shape[0]
    hs = 1.0 / (m * SUB)
    g2 = 0.0
    for d in range(k - 1, -1, -1):  # u's digits, last variable first
        v = u % SUB
        u //= SUB
        cd = qc[d] + off[d]
        lo = (cd * SUB + v) * hs
        hi = (cd * SUB + v + 1) * hs
        gap = 0.0
        if period[d] > 0.0:
            gap = _circle_gap(q[d], ((cd % m) * SUB + v) * hs, hs)
        elif q[d] < lo and not (cd == 0 and v == 0):
            gap = lo - q[d]
        elif q[d] > hi and not (cd == m - 1 and v == SUB - 1):
            gap = q[d] - hi
        g2 += gap * gap
    return g2


@nb.njit(cache=True)
def _ring_cell(t: int, r: int, qc: np.ndarray, m: int, off: np.ndarray, period: np.ndarray) -> int:
    """The flat index of the t-th cell of the (2r + 1)^k box around q's cell qc if it lies on the box's
    outer ring (or r == 0) and inside the grid (round the circle where a variable wraps: each of its
    cells at one offset only), else -1; its offset from qc is left in `off`."""
    side = 2 * r + 1
    ring = r == 0
    c = 0
    for d in range(qc.shape[0]):
        o = t % side - r
        t //= side
        off[d] = o
        if o == r or o == -r:
            ring = True
        cd = qc[d] + o
        if period[d] > 0.0:
            if o < -(m // 2) or o > (m - 1) // 2:
                return -1
            cd = cd % m
        elif cd < 0 or cd >= m:
            return -1
        c = c * m + cd
    return c if ring else -1


@nb.njit(cache=True)
def _sub_box(
    q: np.ndarray, qc: np.ndarray, off: np.ndarray, m: int, reach: float, lo_v: np.ndarray, hi_v: np.ndarray,
    period: np.ndarray,
) -> int:  # fmt: skip
    """The box of sub-cells of the cell at offset `off` that overlaps [q - reach, q + reach]: its
    per-variable bounds into lo_v and hi_v, and the number of sub-cells in it."""
    total = 1
    for d in range(q.shape[0]):
        base = (qc[d] + off[d]) * SUB
        if reach == np.inf or period[d] > 0.0:
            lo_v[d], hi_v[d] = 0, SUB - 1
        else:
            lo_v[d] = min(max(int(np.floor((q[d] - reach) * m * SUB)) - base, 0), SUB - 1)
            hi_v[d] = min(max(int(np.floor((q[d] + reach) * m * SUB)) - base, 0), SUB - 1)
        total *= hi_v[d] - lo_v[d] + 1
    return total


@nb.njit(cache=True)
def bucket_nearest_first(
    q: np.ndarray,
    states: np.ndarray,
    index: BucketArrays,
    m: int,
    b2: float,
    min_fraction: float,
    min_weight: float,
    out_idx: np.ndarray,
    out_dist: np.ndarray,
    period: np.ndarray,
) -> tuple[int, float]:
    """The included instances at q, nearest first, and their total weight (same answer as the brute force).

    Cells and sub-cells whose box, and instances whose distance, lie beyond the current radius (with
    a margin far above rounding) are skipped: the radius only shrinks, so they could never be included.
    """
    head, nxt, sub_of, sub_head = index.head, index.next, index.sub_of, index.sub_head
    k = q.shape[0]
    h = 1.0 / m
    qc = np.empty(k, dtype=np.int64)
    for d in range(k):
        qc[d] = min(max(int(q[d] * m), 0), m - 1)
    spread = b2 * np.log(1.0 / min_fraction)
    max_d = np.sqrt(-b2 * np.log(min_weight)) if min_weight > 0 else np.inf
    floor = WeightFloor(min_weight, np.log(min_weight) if min_weight > 0 else -np.inf)
    count, nearest = 0, np.inf
    off = np.empty(k, dtype=np.int64)
    lo_v = np.empty(k, dtype=np.int64)
    hi_v = np.empty(k, dtype=np.int64)
    for r in range(m):
        radius = _radius(nearest, out_dist, count, spread, max_d)
        lower = (r - 1) * h if r > 0 else 0.0
        if lower > radius:
            break
        total_cells = (2 * r + 1) ** k
        for t in range(total_cells):
            c = _ring_cell(t, r, qc, m, off, period)
            if c < 0:
                continue
            reach = _reach(_radius(nearest, out_dist, count, spread, max_d))
            if _cell_gap2(q, qc, off, m, h, period) > reach * reach:
                continue
            slot = sub_of[c]
            if slot < 0:
                count, reach, nearest = _scan(
                    head[c], q, states, nxt, b2, floor, out_idx, out_dist, count, reach, nearest, period
                )
                continue
            # q's own sub-cell first (its instances are the likeliest nearest: the reach shrinks
            # early), then the box of sub-cells that overlaps [q - reach, q + reach], each checked
            # against the reach as it shrinks.
            own = sub_of_state(q, m) if r == 0 else -1
            if own >= 0 and sub_head[slot, own] >= 0:
                count, reach, nearest = _scan(
                    sub_head[slot, own], q, states, nxt, b2, floor, out_idx, out_dist, count, reach,
                    nearest, period,
                )  # fmt: skip
                reach = min(reach, _reach(_radius(nearest, out_dist, count, spread, max_d)))
            for t in range(_sub_box(q, qc, off, m, reach, lo_v, hi_v, period)):
                u = 0
                rest = t
                for d in range(k):
                    span = hi_v[d] - lo_v[d] + 1
                    u = u * SUB + lo_v[d] + rest % span
                    rest //= span
                i = sub_head[slot, u]
                if i >= 0 and u != own and _sub_gap2(q, qc, off, u, m, period) <= reach * reach:
                    count, reach, nearest = _scan(
                        i, q, states, nxt, b2, floor, out_idx, out_dist, count, reach, nearest, period
                    )
    sort_ascending(out_idx, out_dist, count)
    return cutoff(out_dist, count, b2, min_fraction)


@nb.njit(cache=True)
def nearest_first_at(
    q: np.ndarray, states: np.ndarray, index_t: tuple, m: int, b2: float, min_fraction: float,
    min_weight: float, out_idx: np.ndarray, out_dist: np.ndarray, period: np.ndarray,
) -> tuple[int, float]:  # fmt: skip
    """`bucket_nearest_first` called from Python: the index as a plain tuple (`plain.py`)."""
    index = BucketArrays(*index_t)
    return bucket_nearest_first(q, states, index, m, b2, min_fraction, min_weight, out_idx, out_dist, period)


BUCKET_CELLS = {1: 64, 2: 32, 3: 12, 4: 8}
"""Bucket cells per variable by the number of state variables (about 1,000-4,000 cells)."""
