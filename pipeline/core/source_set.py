"""Several instance sources as one, and whether a source's data ever end an episode.

They live in `core` because both the transfer stage (`learn --source A --source B`) and the learner's
relevance guard use them, and the learner may not import the transfer stage.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.core.instances import Neighbours

DEFAULT_K = 20
"""The paper's limit of source instances per (x, a) (Section 5); the source index's default too."""


def ends_episodes(source: object) -> bool:
    """Whether a source's data hold an instance that ended its episode (a `SourceIndex`'s recorded
    `terminated` flags; True for an `InstanceSource` that does not say, so that nothing is held back)."""
    instances = getattr(source, "instances", None)
    terminated = getattr(instances, "terminated", None)
    return True if terminated is None else bool(np.asarray(terminated).any())


class SourceSet:
    """Several `InstanceSource`s as one (`timbrel learn --source A --source B`).

    An answer takes each source's own nearest-first answer and merges them by a priority per query
    row and source (lower first; `inf`: leave that source out of that row); within one priority, the
    sources' instances interleave, first of each, then second of each, in the sources' order. Plain
    `neighbours` gives every source the same priority. Rounds are of one instance (`round_size` 1) unless
    there is a single source, whose rounds are kept.
    """

    def __init__(self, sources: list[Any], names: list[str] | None = None) -> None:
        if not sources:
            raise ValueError("a SourceSet needs at least one source")
        self.members = list(sources)
        self.names = list(names) if names is not None else [_name(s, j) for j, s in enumerate(sources)]
        if len(self.names) != len(self.members):
            raise ValueError(f"{len(self.members)} sources but {len(self.names)} names")

    def __len__(self) -> int:
        return len(self.members)

    def neighbours(self, xs: np.ndarray, action: int, k: int = DEFAULT_K) -> Neighbours:
        xs = np.asarray(xs, dtype=np.float64)
        return self.ranked(xs, action, k, np.zeros((len(xs), len(self.members))))

    def ranked(self, xs: np.ndarray, action: int, k: int, priority: np.ndarray) -> Neighbours:
        """Up to `k` instances per row of `xs`, merged by `priority` ((m, n_sources), lower first)."""
        xs = np.asarray(xs, dtype=np.float64)
        m, n = len(xs), len(self.members)
        use = np.isfinite(priority)
        answers: list[Neighbours] = []
        for j, src in enumerate(self.members):
            rows = np.flatnonzero(use[:, j])
            if len(rows) == m:
                answers.append(src.neighbours(xs, action, k))
                continue
            full = empty_neighbours(xs, k, 1)
            if len(rows):
                part = src.neighbours(xs[rows], action, k)
                for name in ("states", "next_states", "rewards", "terminated", "valid"):
                    getattr(full, name)[rows] = getattr(part, name)
            answers.append(full)
        if n == 1:
            a = answers[0]
            return Neighbours(
                a.states, a.next_states, a.rewards, a.terminated, a.valid & use[:, :1],
                getattr(self.members[0], "round_size", a.round_size),
            )  # fmt: skip
        valid = np.concatenate([a.valid for a in answers], axis=1)  # (m, n k), source j's at j k ...
        pos = np.tile(np.arange(k), n)[None, :]
        src_no = np.repeat(np.arange(n), k)[None, :]
        prio = np.where(use, priority, np.inf)[:, src_no[0]]
        key = np.where(valid, prio * (k * n + 1.0) + pos * n + src_no, np.inf)
        order = np.argsort(key, axis=1, kind="stable")[:, :k]

        def take(name: str) -> np.ndarray:
            a = np.concatenate([getattr(x, name) for x in answers], axis=1)
            idx = order if a.ndim == 2 else order[:, :, None]
            return np.take_along_axis(a, idx, axis=1)

        return Neighbours(
            take("states"), take("next_states"), take("rewards"), take("terminated"),
            np.take_along_axis(valid, order, axis=1), 1,
        )  # fmt: skip


def empty_neighbours(xs: np.ndarray, k: int, round_size: int) -> Neighbours:
    """No neighbour for any of the rows `xs` (every `valid` False), `k` wide."""
    m, d = xs.shape
    return Neighbours(
        states=np.zeros((m, k, d)),
        next_states=np.zeros((m, k, d)),
        rewards=np.zeros((m, k)),
        terminated=np.zeros((m, k), dtype=bool),
        valid=np.zeros((m, k), dtype=bool),
        round_size=round_size,
    )


def _name(source: object, j: int) -> str:
    """A source's name for messages: its instances' origin, else its place."""
    origin = getattr(getattr(source, "instances", None), "origin", None)
    return str(origin) if origin else f"source {j + 1}"
