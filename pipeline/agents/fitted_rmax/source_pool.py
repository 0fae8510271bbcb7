"""The source instances a model has fetched, each distinct one stored once.

Neighbouring grid points ask the source for nearly the same nearest
instances, so a copy per (a, x, slot) would hold each instance many times
over: at the `original` preset (17^4 points x 5 actions x 20 slots) 0.56 GiB
for 1.36 million distinct instances. The model keeps, per slot, an int32
index into a `SourcePool`, through which the kernels read the instances'
float64 values.
"""

from __future__ import annotations

import numpy as np

from pipeline.agents.fitted_rmax.rows import InstanceArrays

_MIX = np.uint64(0x100000001B3)  # the FNV-1 64-bit prime: mixes one 64-bit word into the hash


def _hash(bits: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row of 64-bit words (FNV-1 style, words for bytes)."""
    h = np.zeros(bits.shape[0], dtype=np.uint64)
    for c in range(bits.shape[1]):
        h *= _MIX  # wraps modulo 2^64, as a hash should
        h ^= bits[:, c]
    return h


def distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse) for a 2-D float64 array: rows[first] are its distinct rows (bit for bit, so
    -0.0 and 0.0 differ), each given by its first occurrence, and rows[first][inverse] is rows.

    Rows are hashed and grouped by hash; a row whose hash another row took (a collision) gets an entry
    of its own, so the answer is exact whatever the hash.
    """
    bits = np.ascontiguousarray(rows, dtype=np.float64).view(np.uint64)
    _, first, inverse = np.unique(_hash(bits), return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    clash = np.flatnonzero((bits != bits[first[inverse]]).any(axis=1))
    if len(clash):
        inverse[clash] = len(first) + np.arange(len(clash))
        first = np.concatenate([first, clash])
    return first, inverse


class SourcePool:
    """Scaled source instances (state, s' - s, reward, terminated), each stored once, grown on demand.

    Instances are found again by hash (a sorted table of the stored instances' hashes), checked bit for
    bit, so that a model asking for a few rows at a time stores what neighbouring rows share only once.
    """

    def __init__(self, n_dims: int) -> None:
        self.n_dims = n_dims
        self.n = 0
        """Instances stored; the arrays may be longer (capacity)."""
        self.state = np.zeros((0, n_dims))
        self.delta = np.zeros((0, n_dims))
        self.reward = np.zeros(0)
        self.term = np.zeros(0, dtype=np.bool_)
        self._hashes = np.zeros(0, dtype=np.uint64)  # of the stored instances, sorted
        self._where = np.zeros(0, dtype=np.int64)  # the stored instance of each

    def add(self, state: np.ndarray, delta: np.ndarray, reward: np.ndarray, term: np.ndarray) -> np.ndarray:
        """Store the v instances given ((v, d), (v, d), (v,), (v,)) that are not stored yet; return each
        one's int32 index."""
        rows = self._rows(state, delta, reward, term)
        bits = rows.view(np.uint64)
        h = _hash(bits)
        idx = self._stored(h, bits)
        rest = np.flatnonzero(idx < 0)
        first, inverse = distinct_rows(rows[rest])
        base, new = self.n, rows[rest][first]
        self._store(new)
        idx[rest] = base + inverse
        order = np.argsort(h[rest][first], kind="stable")
        at = np.searchsorted(self._hashes, h[rest][first][order])
        self._hashes = np.insert(self._hashes, at, h[rest][first][order])
        self._where = np.insert(self._where, at, base + order)
        if self.n > np.iinfo(np.int32).max:
            raise OverflowError(f"more than 2^31 distinct source instances ({self.n})")
        return idx.astype(np.int32)

    def arrays(self) -> InstanceArrays:
        """The pool's arrays as the kernels take them (the first `n` in use)."""
        return InstanceArrays(state=self.state, delta=self.delta, reward=self.reward, term=self.term)

    def _rows(self, state: np.ndarray, delta: np.ndarray, reward: np.ndarray, term: np.ndarray) -> np.ndarray:
        """Instances as float64 rows (state, delta, reward, terminated as 0/1): hashed and compared so."""
        return np.ascontiguousarray(np.column_stack([state, delta, reward, term.astype(np.float64)]))

    def _stored(self, h: np.ndarray, bits: np.ndarray) -> np.ndarray:
        """Each instance's index where one with its hash is stored and equal bit for bit, else -1."""
        idx = np.full(len(h), -1, dtype=np.int64)
        if len(self._hashes) == 0:
            return idx
        pos = np.minimum(np.searchsorted(self._hashes, h), len(self._hashes) - 1)
        hit = np.flatnonzero(self._hashes[pos] == h)
        where = self._where[pos[hit]]
        stored = self._rows(self.state[where], self.delta[where], self.reward[where], self.term[where])
        same = (stored.view(np.uint64) == bits[hit]).all(axis=1)
        idx[hit[same]] = where[same]
        return idx

    def _store(self, new: np.ndarray) -> None:
        d, base = self.n_dims, self.n
        self._reserve(base + len(new))
        self.state[base : base + len(new)] = new[:, :d]
        self.delta[base : base + len(new)] = new[:, d : 2 * d]
        self.reward[base : base + len(new)] = new[:, 2 * d]
        self.term[base : base + len(new)] = new[:, 2 * d + 1] != 0.0
        self.n = base + len(new)

    def _reserve(self, size: int) -> None:
        have = self.state.shape[0]
        if size <= have:
            return
        grow = max(size, have + have // 2) - have
        self.state = np.concatenate([self.state, np.zeros((grow, self.n_dims))])
        self.delta = np.concatenate([self.delta, np.zeros((grow, self.n_dims))])
        self.reward = np.concatenate([self.reward, np.zeros(grow)])
        self.term = np.concatenate([self.term, np.zeros(grow, dtype=np.bool_)])
