"""The lazy source index: nearest source instances of x_T, translated into the target task.

For a target state x_T and action a_T (the paper's Section 5), `SourceIndex`
takes, for each alternative of χ_S, the source instances of action χ_A(a_T)
(the alternative's own χ_A where the mapping gives it one) nearest to x_T in
the alternative's mapped variables (distances scaled by the variables'
ranges) and translates each by χ^-1: mapped target variables take the source
values, unmapped ones are held at x_T's, in the state and the next state
alike.

Everything is lazy: construction counts instances per action; the first
query for a source action builds one `cKDTree` per distinct set of mapped
source columns over that action's rows (alternatives that map onto the same
columns share it); instances are translated only when a query returns them.

`IndexConfig.merge` orders the alternatives' candidates: `pairs` (default,
the paper's: round robin, nearest of every alternative first),
`whole-pairs` (the same order, added a whole round or none) or `nearest`
(all by scaled distance). `IndexConfig.terminal` keeps the source's
`terminated` flag (`source`) or only where the translated next state meets
the target's goal (`target-goal`). docs/design.md explains the readings;
docs/reproduction.md compares them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.core.instances import Neighbours
from pipeline.core.source_set import DEFAULT_K, empty_neighbours
from pipeline.tasks.spec import TaskSpec
from pipeline.transfer.mapping import InterTaskMapping, StateAlternative
from pipeline.transfer.source import SourceInstances


class NoSourceDataWarning(UserWarning):
    """A mapped source action has no recorded instance: its target actions get no source help."""


def _merge_nearest(distance: np.ndarray, rank: np.ndarray) -> np.ndarray:
    return np.argsort(distance, axis=1, kind="stable")


def _merge_pairs(distance: np.ndarray, rank: np.ndarray) -> np.ndarray:
    return np.lexsort((distance, np.broadcast_to(rank, distance.shape)), axis=1)


def _terminal_as_recorded(terminated: np.ndarray, next_states: np.ndarray, target: TaskSpec) -> np.ndarray:
    return terminated


def _terminal_at_target_goal(terminated: np.ndarray, next_states: np.ndarray, target: TaskSpec) -> np.ndarray:
    return terminated & target.at_goal(next_states)


TERMINALS: dict[str, Callable[[np.ndarray, np.ndarray, TaskSpec], np.ndarray]] = {
    "source": _terminal_as_recorded,
    "target-goal": _terminal_at_target_goal,
}
"""Whether a translated instance ends its episode: (source flags, translated next states, target) -> flags."""

MERGES: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "pairs": _merge_pairs,
    "nearest": _merge_nearest,
    "whole-pairs": _merge_pairs,
}
"""How candidates of several alternatives are ordered: (m, c) distances, (c,) ranks -> (m, c) order."""

WHOLE_ROUNDS = frozenset({"whole-pairs"})
"""Merges whose rounds (one instance per alternative) the learner adds whole (`Neighbours.round_size`)."""


@dataclass(frozen=True)
class IndexConfig:
    """Settings of the source index."""

    merge: str = "pairs"
    """How alternatives are interleaved: `pairs` (round robin, the paper's), `nearest` (distance order)
    or `whole-pairs` (round robin, and the learner adds a whole round or none)."""
    terminal: str = "source"
    """A translated instance is terminal: `source` as recorded (the paper is silent), `target-goal` only
    if it was and its translated next state also meets the target task's goal."""
    leafsize: int = 32
    """Points per cKDTree leaf."""
    balanced_tree: bool = False
    """cKDTree median splits (slower build) instead of sliding-midpoint splits."""
    workers: int = 1
    """Threads per cKDTree query (-1: all cores)."""

    def __post_init__(self) -> None:
        if self.merge not in MERGES:
            raise ValueError(f"unknown merge {self.merge!r}; choose one of {', '.join(MERGES)}")
        if self.terminal not in TERMINALS:
            raise ValueError(f"unknown terminal {self.terminal!r}; choose one of {', '.join(TERMINALS)}")


@dataclass(frozen=True)
class IndexStats:
    """What the index has done so far (nothing, until it is asked)."""

    source_instances: int
    """Number of source instances it serves from."""
    trees_built: int
    """cKDTrees built so far."""
    indexed_points: int
    """Points in those trees (each a row of one action's mapped columns)."""
    queries: int
    """Calls to `neighbours`."""
    instances_translated: int
    """Translated target instances returned so far."""


@dataclass(frozen=True)
class _Projection:
    """One alternative of χ_S, ready to query."""

    target_columns: np.ndarray
    source_columns: np.ndarray
    low: np.ndarray
    """Lower bounds of the mapped source variables."""
    span: np.ndarray
    """Their ranges."""
    key: tuple[int, ...]
    """Source columns: alternatives with the same key share a tree."""

    @classmethod
    def of(cls, alt: StateAlternative, source: TaskSpec) -> _Projection:
        cols = alt.source_columns
        key = tuple(int(c) for c in cols)
        return cls(alt.target_columns, cols, source.low[cols], (source.high - source.low)[cols], key)


@dataclass(frozen=True)
class _Tree:
    tree: cKDTree
    rows: np.ndarray
    """(n_a,) source rows of the tree's points."""


class SourceIndex:
    """TIMBREL's mapping stage over one source: an `InstanceSource` for the target learner."""

    def __init__(
        self, mapping: InterTaskMapping, instances: SourceInstances, config: IndexConfig | None = None
    ) -> None:
        if instances.task != mapping.source:
            raise ValueError(
                f"{instances.origin} holds task {instances.task.id!r}, but mapping {mapping.origin} "
                f"is for source task {mapping.source.id!r}"
            )
        if instances.n == 0:
            raise ValueError(f"{instances.origin} holds no instances; record a source run first")
        self.mapping = mapping
        self.instances = instances
        self.config = config or IndexConfig()
        self.counts = np.bincount(instances.action, minlength=mapping.source.n_actions)
        """Source instances per source action."""
        self._rows: dict[int, np.ndarray] = {}
        self._trees: dict[tuple[int, tuple[int, ...]], _Tree] = {}
        self._queries = 0
        self._translated = 0
        self._last: dict[tuple[tuple[int, ...], int], tuple[bytes, Neighbours, int]] = {}
        self._projections = tuple(_Projection.of(alt, mapping.source) for alt in mapping.alternatives)
        self._chi_a = tuple(
            tuple(mapping.source_action(a, j) for j in range(len(mapping.alternatives)))
            for a in range(mapping.target.n_actions)
        )
        """χ_A as indices: for each target action, the source action of each alternative."""
        self.round_size = len(self._projections) if self.config.merge in WHOLE_ROUNDS else 1
        """`Neighbours.round_size` of every answer."""
        self._warn_missing()

    def _warn_missing(self) -> None:
        for a_s in sorted({a for per_alt in self._chi_a for a in per_alt}):
            if self.counts[a_s] == 0:
                warnings.warn(
                    f"{self.instances.origin} has no instance of source action "
                    f"{self.mapping.source.action_names[a_s]!r}: target action(s) "
                    f"{', '.join(self.mapping.target_actions_of(a_s))} get no source help",
                    NoSourceDataWarning,
                    stacklevel=3,
                )

    @property
    def stats(self) -> IndexStats:
        return IndexStats(
            source_instances=self.instances.n,
            trees_built=len(self._trees),
            indexed_points=sum(t.tree.n for t in self._trees.values()),
            queries=self._queries,
            instances_translated=self._translated,
        )

    def _tree(self, source_action: int, projection: _Projection) -> _Tree:
        found = self._trees.get((source_action, projection.key))
        if found is None:
            rows = self._rows.get(source_action)
            if rows is None:
                dtype = np.int32 if self.instances.n < 2**31 else np.int64
                rows = np.flatnonzero(self.instances.action == source_action).astype(dtype, copy=False)
                self._rows[source_action] = rows
            points = np.asarray(self.instances.state)[np.ix_(rows, projection.source_columns)]
            points = points.astype(np.float64, copy=False)
            points -= projection.low
            points /= projection.span
            tree = cKDTree(
                points,
                leafsize=self.config.leafsize,
                balanced_tree=self.config.balanced_tree,
                copy_data=False,
            )
            found = self._trees[(source_action, projection.key)] = _Tree(tree, rows)
        return found

    def warm(self) -> None:
        """Build every tree now (benchmarks; a learner never needs to)."""
        for per_alt in sorted(set(self._chi_a)):
            for a_s, projection in zip(per_alt, self._projections, strict=True):
                if self.counts[a_s]:
                    self._tree(a_s, projection)

    def _candidates(
        self, xs: np.ndarray, source_actions: tuple[int, ...], k: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each alternative's k nearest: (m, c) distances and rows, (c,) alternative numbers, ranks."""
        dists, rows, alt_no, rank = [], [], [], []
        for j, p in enumerate(self._projections):
            if self.counts[source_actions[j]] == 0:  # this alternative's source action has no instance
                continue
            entry = self._tree(source_actions[j], p)
            kk = min(k, entry.tree.n)
            dist, pos = entry.tree.query(
                (xs[:, p.target_columns] - p.low) / p.span, k=kk, workers=self.config.workers
            )
            if kk == 1:
                dist, pos = dist[:, None], pos[:, None]
            dists.append(dist)
            rows.append(entry.rows[pos])
            alt_no.append(np.full(kk, j))
            rank.append(np.arange(kk))
        if len(dists) == 1:
            return dists[0], rows[0], alt_no[0], rank[0]
        return (
            np.concatenate(dists, axis=1),
            np.concatenate(rows, axis=1),
            np.concatenate(alt_no),
            np.concatenate(rank),
        )

    def neighbours(self, xs: np.ndarray, action: int, k: int = DEFAULT_K) -> Neighbours:
        """Up to `k` translated source instances of target action `action` near each row of `xs`.

        `xs` (m, d_T) are raw target states; the answer is in raw target
        coordinates, padded to width k, ordered as `IndexConfig.merge` says.
        """
        target = self.mapping.target
        xs = np.asarray(xs, dtype=np.float64)
        if xs.ndim != 2 or xs.shape[1] != target.n_dims:
            raise ValueError(
                f"xs must have shape (m, {target.n_dims}) for task {target.id!r}, got {xs.shape}"
            )
        if k < 1:
            raise ValueError(f"k must be at least 1, got {k}")
        self._queries += 1
        m = len(xs)
        if not 0 <= action < len(self._chi_a):
            self.mapping.source_action(action)  # raises the out-of-range error
        source_actions = self._chi_a[action]
        if not any(self.counts[a_s] for a_s in source_actions) or m == 0:
            return empty_neighbours(xs, k, self.round_size)
        key = xs.tobytes() if m == 1 else b""
        last = self._last.get((source_actions, k))
        if key and last is not None and last[0] == key:
            # Target actions mapped onto one source action get the same answer at one state (a
            # learner acting asks every action in turn): reuse it, the source never changes.
            self._translated += last[2]
            return last[1]
        dist, rows, alt_no, rank = self._candidates(xs, source_actions, k)
        if len(set(alt_no.tolist())) == 1:  # one tree's answer is already nearest first
            chosen_alt, chosen_rows = alt_no[None, :].repeat(m, axis=0), rows
        else:
            order = MERGES[self.config.merge](dist, rank)[:, :k]
            chosen_alt, chosen_rows = alt_no[order], np.take_along_axis(rows, order, 1)
        neighbours = _pad(self._translate(xs, chosen_alt, chosen_rows), k)
        self._translated += chosen_rows.size
        if key:
            self._last[(source_actions, k)] = (key, neighbours, chosen_rows.size)
        return neighbours

    def _translate(self, xs: np.ndarray, alt_no: np.ndarray, rows: np.ndarray) -> Neighbours:
        """χ^-1 of the chosen source rows, unmapped variables held at x_T (state and next state)."""
        m, width = rows.shape
        states = np.repeat(xs[:, None, :], width, axis=1)
        next_states = states.copy()
        src = self.instances
        chosen_state, chosen_next = src.state[rows], src.next_state[rows]  # (m, width, d_S)
        for j, alt in enumerate(self.mapping.alternatives):
            mine = (alt_no == j)[:, :, None]
            tcols, scols = alt.target_columns, alt.source_columns
            states[:, :, tcols] = np.where(mine, chosen_state[:, :, scols], states[:, :, tcols])
            next_states[:, :, tcols] = np.where(mine, chosen_next[:, :, scols], next_states[:, :, tcols])
        return Neighbours(
            states=states,
            next_states=next_states,
            rewards=np.asarray(src.reward[rows], dtype=np.float64),
            terminated=TERMINALS[self.config.terminal](
                np.asarray(src.terminated[rows], dtype=bool), next_states, self.mapping.target
            ),
            valid=np.ones((m, width), dtype=bool),
            round_size=self.round_size,
        )


def _pad(n: Neighbours, k: int) -> Neighbours:
    width = n.valid.shape[1]
    if width == k:
        return n
    extra = k - width

    def pad(a: np.ndarray) -> np.ndarray:
        return np.pad(a, [(0, 0), (0, extra)] + [(0, 0)] * (a.ndim - 2))

    return Neighbours(
        pad(n.states), pad(n.next_states), pad(n.rewards), pad(n.terminated), pad(n.valid), n.round_size
    )
