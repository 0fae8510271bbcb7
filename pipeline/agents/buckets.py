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
cells); each cell is an append-only linked list (`head`, `next`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.agents.averager import cutoff


@nb.njit(cache=True)
def cell_of(s: np.ndarray, m: int) -> int:
    c = 0
    for d in range(s.shape[0]):
        i = min(max(int(s[d] * m), 0), m - 1)
        c = c * m + i
    return c


@nb.njit(cache=True)
def bucket_add(head: np.ndarray, nxt: np.ndarray, s: np.ndarray, i: int, m: int) -> None:
    """Add instance i at scaled state s (nxt must have room for index i)."""
    c = cell_of(s, m)
    nxt[i] = head[c]
    head[c] = i


@nb.njit(cache=True)
def _offer(i: int, d: float, idx: np.ndarray, dist: np.ndarray, m_: int) -> int:
    """Insert (d, i) into the sorted top-K buffer holding m_ entries; return the new count."""
    k_cap = idx.shape[0]
    if m_ == k_cap and (d > dist[m_ - 1] or (d == dist[m_ - 1] and i > idx[m_ - 1])):
        return m_
    pos = m_ if m_ < k_cap else k_cap - 1
    while pos > 0 and (dist[pos - 1] > d or (dist[pos - 1] == d and idx[pos - 1] > i)):
        pos -= 1
    last = m_ if m_ < k_cap else k_cap - 1
    for k in range(last, pos, -1):
        idx[k] = idx[k - 1]
        dist[k] = dist[k - 1]
    idx[pos] = i
    dist[pos] = d
    return min(m_ + 1, k_cap)


@nb.njit(cache=True)
def _radius(out_dist: np.ndarray, count: int, spread: float, max_d: float) -> float:
    """How far an instance can lie and still be included, given the `count` nearest found so far."""
    if count == 0:
        return max_d
    radius = min(np.sqrt(out_dist[0] ** 2 + spread), max_d)
    if count == out_dist.shape[0]:
        radius = min(radius, out_dist[count - 1])
    return radius


@nb.njit(cache=True)
def _cell_gap2(q: np.ndarray, qc: np.ndarray, off: np.ndarray, m: int, h: float) -> float:
    """Squared distance from q to the cell at offset `off` from q's cell (edge cells reach to infinity)."""
    g2 = 0.0
    for d in range(q.shape[0]):
        cd = qc[d] + off[d]
        gap = 0.0
        if off[d] > 0:
            gap = cd * h - q[d]
        elif off[d] < 0 and cd < m - 1:
            gap = q[d] - (cd + 1) * h
        if gap > 0.0:
            g2 += gap * gap
    return g2


@nb.njit(cache=True)
def bucket_nearest_first(
    q: np.ndarray,
    states: np.ndarray,
    head: np.ndarray,
    nxt: np.ndarray,
    m: int,
    b2: float,
    min_fraction: float,
    min_weight: float,
    out_idx: np.ndarray,
    out_dist: np.ndarray,
) -> tuple[int, float]:
    """The included instances at q, nearest first, and their total weight (same answer as the brute force).

    Cells whose box, and instances whose distance, lie beyond the current radius (with a margin far
    above rounding) are skipped: the radius only shrinks, so they could never be included.
    """
    k = q.shape[0]
    h = 1.0 / m
    qc = np.empty(k, dtype=np.int64)
    for d in range(k):
        qc[d] = min(max(int(q[d] * m), 0), m - 1)
    spread = b2 * np.log(1.0 / min_fraction)
    max_d = np.sqrt(-b2 * np.log(min_weight)) if min_weight > 0 else np.inf
    count = 0
    off = np.empty(k, dtype=np.int64)
    for r in range(m):
        radius = _radius(out_dist, count, spread, max_d)
        lower = (r - 1) * h if r > 0 else 0.0
        if lower > radius:
            break
        side = 2 * r + 1
        total_cells = side**k
        for t in range(total_cells):
            u = t
            ring = False
            inside = True
            c = 0
            for d in range(k):
                o = u % side - r
                u //= side
                off[d] = o
                if o == r or o == -r:
                    ring = True
                cd = qc[d] + o
                if cd < 0 or cd >= m:
                    inside = False
                    break
                c = c * m + cd
            if not inside or not (ring or r == 0):
                continue
            radius = _radius(out_dist, count, spread, max_d)
            reach = radius * (1.0 + 1e-9) + 1e-12
            if _cell_gap2(q, qc, off, m, h) > reach * reach:
                continue
            i = head[c]
            while i >= 0:
                d2 = 0.0
                for d in range(k):
                    diff = states[i, d] - q[d]
                    d2 += diff * diff
                if d2 <= reach * reach and np.exp(-d2 / b2) >= min_weight:
                    count = _offer(i, np.sqrt(d2), out_idx, out_dist, count)
                    if count == out_idx.shape[0]:
                        reach = min(reach, out_dist[count - 1] * (1.0 + 1e-9) + 1e-12)
                i = nxt[i]
    return cutoff(out_dist, count, b2, min_fraction)
