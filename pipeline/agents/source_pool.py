"""The source instances a model has fetched, each distinct one stored once.

Neighbouring grid points ask the source for nearly the same nearest
instances, so a copy per (a, x, slot), as the model kept them, holds each
instance many times over: at the `original` preset (17^4 points x 5 actions
x 20 slots) that was 0.56 GiB for a few thousand distinct instances per
action. The model now keeps, per slot, an int32 index into a `SourcePool`.
The kernels read the same float64 values as before, in the same order, so
the rows (and the learning) are unchanged.
"""

from __future__ import annotations

import numpy as np

_MIX = np.uint64(0x100000001B3)  # the FNV-1 64-bit prime: mixes one 64-bit word into the hash


def distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse) for a 2-D float64 array: rows[first] are its distinct rows (bit for bit, so
    -0.0 and 0.0 differ), each given by its first occurrence, and rows[first][inverse] is rows.

    Rows are hashed and grouped by hash; a row whose hash another row took (a collision) gets an entry
    of its own, so the answer is exact whatever the hash.
    """
    bits = np.ascontiguousarray(rows, dtype=np.float64).view(np.uint64)
    h = np.zeros(bits.shape[0], dtype=np.uint64)
    for c in range(bits.shape[1]):
        h *= _MIX  # wraps modulo 2^64, as a hash should
        h ^= bits[:, c]
    _, first, inverse = np.unique(h, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    clash = np.flatnonzero((bits != bits[first[inverse]]).any(axis=1))
    if len(clash):
        inverse[clash] = len(first) + np.arange(len(clash))
        first = np.concatenate([first, clash])
    return first, inverse


class SourcePool:
    """Scaled source instances (state, s' - s, reward, terminated), each stored once, grown on demand."""

    def __init__(self, n_dims: int) -> None:
        self.n_dims = n_dims
        self.n = 0
        """Instances stored; the arrays may be longer (capacity)."""
        self.state = np.zeros((0, n_dims))
        self.delta = np.zeros((0, n_dims))
        self.reward = np.zeros(0)
        self.term = np.zeros(0, dtype=np.bool_)

    def add(self, state: np.ndarray, delta: np.ndarray, reward: np.ndarray, term: np.ndarray) -> np.ndarray:
        """Store the v instances given ((v, d), (v, d), (v,), (v,)); return each one's int32 index.

        Instances repeated within one call are stored once; ones stored by an earlier call are stored
        again (after the model's first fetch, which asks for every row at once, fetches are few).
        """
        d = self.n_dims
        rows = np.column_stack([state, delta, reward, term.astype(np.float64)])
        first, inverse = distinct_rows(rows)
        new = rows[first]
        base = self.n
        self._reserve(base + len(new))
        self.state[base : base + len(new)] = new[:, :d]
        self.delta[base : base + len(new)] = new[:, d : 2 * d]
        self.reward[base : base + len(new)] = new[:, 2 * d]
        self.term[base : base + len(new)] = new[:, 2 * d + 1] != 0.0
        self.n = base + len(new)
        if self.n > np.iinfo(np.int32).max:
            raise OverflowError(f"more than 2^31 distinct source instances ({self.n})")
        return (base + inverse).astype(np.int32)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(state, delta, reward, term) as the kernels take them (`rows.InstanceArrays`)."""
        return self.state, self.delta, self.reward, self.term

    def _reserve(self, size: int) -> None:
        have = self.state.shape[0]
        if size <= have:
            return
        grow = max(size, have + have // 2) - have  # exact for the first, large fetch
        self.state = np.concatenate([self.state, np.zeros((grow, self.n_dims))])
        self.delta = np.concatenate([self.delta, np.zeros((grow, self.n_dims))])
        self.reward = np.concatenate([self.reward, np.zeros(grow)])
        self.term = np.concatenate([self.term, np.zeros(grow, dtype=np.bool_)])
