"""The tuple schema shared by every storage format: typed arrays, the episode index, the checks.

A dataset holds `(s, a, r, s')` tuples, one row per transition, ordered by
episode and step. Every format stores exactly these eight columns; readers
return them as a `TupleArrays` and every check here names the row it rejects.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCHEMA_VERSION = 2
"""Version of the dataset layout (manifest fields, columns, MCAP messages) this code writes.

Version 2 stores the task as data (`TaskSpec.to_dict`: variables, actions, step limit, reward range,
discount, success rule); version 1 stored a Mountain Car task with its physics. Both are read
(`READABLE_VERSIONS`); a dataset rewritten by this code (append, repair) becomes version 2."""

READABLE_VERSIONS = (1, 2)
"""The layout versions this code reads."""

MANIFEST = "manifest.json"
"""Name of the manifest inside a dataset folder."""

COLUMNS: tuple[str, ...] = (
    "episode",
    "step",
    "state",
    "action",
    "reward",
    "next_state",
    "terminated",
    "truncated",
)
"""The columns of every format, in order."""

DTYPES: dict[str, np.dtype] = {
    "episode": np.dtype(np.int32),
    "step": np.dtype(np.int32),
    "state": np.dtype(np.float64),
    "action": np.dtype(np.int8),
    "reward": np.dtype(np.float64),
    "next_state": np.dtype(np.float64),
    "terminated": np.dtype(np.bool_),
    "truncated": np.dtype(np.bool_),
}
"""NumPy dtype of each column (`state` and `next_state` are (n, d))."""


class DatasetError(ValueError):
    """A dataset that cannot be read or written as asked; the message names the file and what to do."""


@dataclass(frozen=True, eq=False)
class TupleArrays:
    """Transitions as column arrays, one row per transition."""

    episode: np.ndarray
    """(n,) int32: episode index, from 0."""
    step: np.ndarray
    """(n,) int32: step within the episode, from 0."""
    state: np.ndarray
    """(n, d) float64: the state the action was taken in."""
    action: np.ndarray
    """(n,) int8: action index (see the task's actions)."""
    reward: np.ndarray
    """(n,) float64."""
    next_state: np.ndarray
    """(n, d) float64: the state that followed."""
    terminated: np.ndarray
    """(n,) bool: the episode ended at the goal with this transition."""
    truncated: np.ndarray
    """(n,) bool: the episode hit the step limit with this transition."""

    def __len__(self) -> int:
        return int(self.episode.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.state.shape[1])

    def columns(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in COLUMNS}

    def slice(self, start: int, stop: int) -> TupleArrays:
        """Rows `start:stop` (views, no copy)."""
        return TupleArrays(**{k: v[start:stop] for k, v in self.columns().items()})

    def copy(self) -> TupleArrays:
        """The rows in new arrays of their own."""
        return TupleArrays(**{k: v.copy() for k, v in self.columns().items()})

    def take(self, rows: np.ndarray) -> TupleArrays:
        """Rows selected by a boolean mask or an index array (copies)."""
        return TupleArrays(**{k: v[rows] for k, v in self.columns().items()})

    def equals(self, other: TupleArrays) -> bool:
        """Same values and dtypes in every column."""
        a, b = self.columns(), other.columns()
        return all(a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]) for k in a)

    @staticmethod
    def concat(parts: list[TupleArrays], n_dims: int) -> TupleArrays:
        """Rows of every part in order (an empty list gives zero rows of width `n_dims`)."""
        if not parts:
            return empty_tuples(n_dims)
        if len(parts) == 1:
            return parts[0]
        cols = [p.columns() for p in parts]
        return TupleArrays(**{k: np.concatenate([c[k] for c in cols]) for k in COLUMNS})


def empty_tuples(n_dims: int) -> TupleArrays:
    """Zero rows."""
    return TupleArrays(
        **{k: np.zeros((0, n_dims) if k in ("state", "next_state") else (0,), DTYPES[k]) for k in COLUMNS}
    )


@dataclass(frozen=True, eq=False)
class EpisodeIndex:
    """Where each episode lies in the rows of a dataset."""

    episode: np.ndarray
    """(m,) int32: episode ids, ascending from 0."""
    first_row: np.ndarray
    """(m,) int64: row of the episode's first transition."""
    length: np.ndarray
    """(m,) int64: number of transitions."""
    goal: np.ndarray
    """(m,) bool: the episode ended at the goal (its last transition is terminated)."""

    def __len__(self) -> int:
        return int(self.episode.shape[0])

    @staticmethod
    def from_lengths(lengths: np.ndarray, goals: np.ndarray) -> EpisodeIndex:
        lengths = np.asarray(lengths, dtype=np.int64)
        first = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        return EpisodeIndex(
            np.arange(len(lengths), dtype=np.int32), first, lengths, np.asarray(goals, dtype=bool)
        )

    def rows(self, episodes: np.ndarray) -> np.ndarray:
        """Row numbers of the given episodes, in the order given."""
        episodes = np.asarray(episodes, dtype=np.int64)
        bad = episodes[(episodes < 0) | (episodes >= len(self))]
        if bad.size:
            raise DatasetError(f"no episode {int(bad[0])}: the dataset has episodes 0..{len(self) - 1}")
        if episodes.size == 0:
            return np.zeros(0, dtype=np.int64)
        starts, lens = self.first_row[episodes], self.length[episodes]
        offsets = np.arange(int(lens.sum())) - np.repeat(np.cumsum(lens) - lens, lens)
        return np.repeat(starts, lens) + offsets


def _bounds(t: TupleArrays, first_episode: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(first_row, length) of each run of equal `episode` values, and what is wrong with the ids ('' if
    they count up by one from `first_episode`)."""
    n = len(t)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), ""
    ep = t.episode
    change = np.flatnonzero(ep[1:] != ep[:-1])
    first = np.empty(len(change) + 1, np.int64)
    first[0] = 0
    first[1:] = change + 1
    ids = ep[first]
    expected = np.arange(first_episode, first_episode + len(first))
    length = np.empty_like(first)
    length[:-1] = first[1:] - first[:-1]
    length[-1] = n - first[-1]
    if (ids != expected).any():
        bad = int(np.flatnonzero(ids != expected)[0])
        return (
            first,
            length,
            (
                f"episode ids must count up by one in row order, found episode {int(ids[bad])} "
                f"at row {int(first[bad])} where episode {int(expected[bad])} was expected"
            ),
        )
    return first, length, ""


def at_row(t: TupleArrays, row: int) -> str:
    """How messages name a row: `row 17 (episode 0, step 17)`."""
    return f"row {row} (episode {int(t.episode[row])}, step {int(t.step[row])})"


def finite_problem(t: TupleArrays) -> str:
    """The first NaN or infinite state, next state or reward, named by its row ('' if none)."""
    for name in ("state", "next_state", "reward"):
        values = getattr(t, name)
        if np.isfinite(values.sum()):  # fast path: a NaN or inf anywhere makes the sum non-finite
            continue
        ok = np.isfinite(values) if values.ndim == 1 else np.isfinite(values).all(axis=1)
        if ok.all():
            continue  # the sum overflowed, every value is finite
        row = int(np.flatnonzero(~ok)[0])
        return f"{name} is not finite ({values[row].tolist()}) at {at_row(t, row)}"
    return ""


def _chain_breaks(t: TupleArrays, ends: np.ndarray) -> np.ndarray:
    """(n,) bool: `next_state` of the row differs from `state` of the next row of its episode.

    Compared as bytes (int64 views of the float64 values), flat, so one pass
    over the arrays; episode ends are cleared afterwards on the few rows they are.
    """
    n, d = t.state.shape
    a = np.ascontiguousarray(t.next_state).view(np.int64)[:-1]
    b = np.ascontiguousarray(t.state).view(np.int64)[1:]
    differs = (a != b).reshape(max(n - 1, 0), d)
    differs[ends[:-1]] = False  # the last row of an episode has no next step to match
    bad = np.zeros(n, dtype=bool)
    if differs.any():
        bad[:-1] = differs.any(axis=1)
    return bad


def _step_breaks(step: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """(n,) bool: the step is not 0 at an episode's first row, or not the previous step + 1 elsewhere."""
    bad = np.zeros(len(step), dtype=bool)
    bad[1:] = (step[1:] != step[:-1] + 1) & ~last[:-1]
    bad[first] = step[first] != 0
    return bad


def structure_problem(t: TupleArrays, first_episode: int = 0) -> tuple[str, EpisodeIndex | None]:
    """What is wrong with the episodes ('' if nothing) and, when their ids count up, the episode index.

    Steps run 0..len-1; only the last transition of an episode is terminated or
    truncated, and it is one of them; `next_state` of step t equals `state` of
    step t+1; states and rewards are finite. Runs once per recorded episode, so
    it keeps to a few whole-array operations.
    """
    first, length, problem = _bounds(t, first_episode)
    if problem:
        return problem, None
    ids = np.arange(first_episode, first_episode + len(first), dtype=np.int32)
    ends = first + length - 1
    index = EpisodeIndex(ids, first, length, t.terminated[ends])
    problem = finite_problem(t)
    if problem:
        return problem, index
    last = np.zeros(len(t), dtype=bool)
    last[ends] = True
    problems = (
        (lambda: _step_breaks(t.step, first, last), "step does not count 0, 1, 2, ... within its episode"),
        (
            lambda: (t.terminated | t.truncated) & ~last,
            "terminated/truncated is set on a row that is not its episode's last",
        ),
        (
            lambda: ~(t.terminated | t.truncated) & last,
            "the episode's last row is neither terminated nor truncated (a flag is missing)",
        ),
        (lambda: _chain_breaks(t, ends), "next_state differs from the state of the next step"),
    )
    for find, what in problems:
        bad = find()
        if bad.any():
            return f"{what} at {at_row(t, int(np.argmax(bad)))}", index
    return "", index


def check_structure(t: TupleArrays, where: Path, first_episode: int = 0) -> EpisodeIndex:
    """`structure_problem` as a `DatasetError` naming `where`; returns the episode index."""
    problem, index = structure_problem(t, first_episode)
    if problem or index is None:
        raise DatasetError(
            f"{where}: {problem}; the file is corrupt: run timbrel verify --repair on the dataset "
            "or re-record it"
        )
    return index


def as_episodes(t: TupleArrays, first_episode: int, where: Path) -> tuple[TupleArrays, EpisodeIndex]:
    """Coerce whole episodes to the schema dtypes, renumbered from `first_episode`, after checking them.

    The rows' own `episode` values only say where one episode ends and the next begins. The
    columns are not copied when they already have the right dtype and layout.
    """
    if len(t) == 0:
        raise DatasetError(f"{where}: no transitions to write")
    cols = {k: np.ascontiguousarray(v, dtype=DTYPES[k]) for k, v in t.columns().items()}
    ep = cols["episode"]
    starts = np.flatnonzero(ep[1:] != ep[:-1]) + 1
    if starts.size == 0:  # one episode, as when recording
        cols["episode"] = np.full(len(t), first_episode, dtype=np.int32)
    else:
        lengths = np.diff(np.concatenate([[0], starts, [len(t)]]))
        ids = np.arange(first_episode, first_episode + len(lengths), dtype=np.int32)
        cols["episode"] = np.repeat(ids, lengths)
    out = TupleArrays(**cols)
    problem, index = structure_problem(out, first_episode)
    if problem or index is None:
        raise DatasetError(f"{where}: not written, the episodes are broken: {problem}")
    return out, index
