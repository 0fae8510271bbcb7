"""What the tuples must mean for their task, and what each file must say about itself.

Every check is driven by the task's `TaskSpec` (no Mountain Car constants) and
is a few whole-array NumPy operations, so readers run them on every open:

- states and next states are finite and inside every variable's range
  (exactly: the physics clips each position to its walls and each velocity to
  its bound, so a recorded next state at a wall is on the boundary, not past
  it; the learner's relative effects `x + (s' - s)` may leave the ranges, but
  they are computed, never stored);
- actions are indices of the task's actions; every reward lies in the task's reward range;
- episodes: ids count up from 0, steps from 0 without gaps, `next_state`
  chains into the next `state`, at most `max_episode_steps` steps (an episode
  may be truncated sooner: another recorder's time limit), and, where the task
  states a goal test, `terminated` exactly where it holds on the next state;
- the counts (episodes, tuples, per-episode lengths and goals) equal the
  manifest's, and the task, agent and counts a file stores in its own metadata
  equal the manifest's.

Each function returns what is wrong, naming the row, or '' when all is well;
callers add the file and what to do.
"""

from __future__ import annotations

import numpy as np

from pipeline import tasks
from pipeline.store.formats.storage import FileMeta
from pipeline.store.manifest import Manifest
from pipeline.store.schema import EpisodeIndex, TupleArrays, at_row, finite_problem, structure_problem
from pipeline.tasks.spec import TaskSpec


def _first(bad: np.ndarray) -> int | None:
    """Row of the first True (rows, or rows x columns), None if there is none."""
    if not bad.any():
        return None
    return int(np.argmax(bad.any(axis=1) if bad.ndim == 2 else bad))


def _column_bounds(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column min and max of an (n, d) array, one pass each: the rows are folded into blocks 4096 wide,
    since NumPy reduces over a narrow axis (or a strided column) several times slower."""
    n, d = values.shape
    k = max(1, 4096 // d)
    body = n - n % k
    parts = [values[body:]] if body < n else []
    if body:
        blocks = values[:body].reshape(-1, k * d)
        parts += [blocks.min(axis=0).reshape(k, d), blocks.max(axis=0).reshape(k, d)]
    stacked = np.concatenate(parts)
    return stacked.min(axis=0), stacked.max(axis=0)


def _outside(values: np.ndarray, task: TaskSpec) -> tuple[int, int] | None:
    """(row, column) of a value outside its variable's range (the first row of the first such column)."""
    if not len(values):
        return None
    low, high = _column_bounds(values)
    for column, v in enumerate(task.variables):
        if low[column] < v.low or high[column] > v.high:
            col = values[:, column]
            return int(np.argmax((col < v.low) | (col > v.high))), column
    return None


def range_problem(t: TupleArrays, task: TaskSpec, ends: np.ndarray | None = None) -> str:
    """Actions out of the task's indices, states or next states outside a variable's range.

    With `ends` (the last row of every episode, once the chain `next_state` = next `state` holds), only
    those rows' next states are looked at: every other next state is a state already checked.
    """
    if len(t) and (int(t.action.min()) < 0 or int(t.action.max()) >= task.n_actions):
        bad = int(np.argmax((t.action < 0) | (t.action >= task.n_actions)))
        return (
            f"action {int(t.action[bad])} is not an action of task {task.id} "
            f"(0..{task.n_actions - 1}) at {at_row(t, bad)}"
        )
    next_states = t.next_state if ends is None else t.next_state[ends]
    for name, values, where in (("state", t.state, None), ("next_state", next_states, ends)):
        found = _outside(values, task)
        if found is not None:
            row = found[0] if where is None else int(where[found[0]])
            v, value = task.variables[found[1]], float(values[found])
            return f"{name} {v.name} = {value!r} is outside its range [{v.low}, {v.high}] at {at_row(t, row)}"
    return ""


def reward_problem(t: TupleArrays, task: TaskSpec) -> str:
    low, high = task.reward_range
    bad = _first((t.reward < low) | (t.reward > high))
    if bad is None:
        return ""
    value = float(t.reward[bad])
    if low == high:
        return f"reward {value!r} where task {task.id} gives {low} every step, at {at_row(t, bad)}"
    return f"reward {value!r} outside task {task.id}'s range [{low}, {high}], at {at_row(t, bad)}"


def goal_reached(next_state: np.ndarray, task: TaskSpec) -> np.ndarray:
    """(n,) bool: the task's goal condition holds on each next state (never, for a task without one)."""
    reached = np.zeros(len(next_state), dtype=bool)
    if task.goal is not None:
        reached[:] = True
        for name, threshold in task.goal:
            reached &= next_state[:, task.index(name)] >= threshold
    return reached


def ending_problem(t: TupleArrays, task: TaskSpec) -> str:
    """Episodes longer than the step limit, terminated off the goal or not at it.

    An episode may be truncated before the limit: data recorded elsewhere (a Minari dataset of
    Gymnasium's 200-step MountainCar-v0, a collection stopped mid-episode) ends its episodes at its own
    time limit; the episode structure check refuses a flag off an episode's last row."""
    limit = task.max_episode_steps
    if len(t) and int(t.step.max()) >= limit:
        beyond = int(np.argmax(t.step >= limit))
        return f"step beyond task {task.id}'s {limit}-step limit at {at_row(t, beyond)}"
    if task.goal is None:
        return ""  # no goal test stated: a task may end by its own rule (Acrobot, CartPole)
    row = _first(t.terminated != goal_reached(t.next_state, task))
    if row is None:
        return ""
    goal = " and ".join(f"{n} >= {v}" for n, v in task.goal)
    if t.terminated[row]:
        return f"terminated where next_state does not reach the goal ({goal}) at {at_row(t, row)}"
    return f"next_state reaches the goal ({goal}) but the episode is not terminated at {at_row(t, row)}"


def values_problem(t: TupleArrays, task: TaskSpec, ends: np.ndarray | None = None) -> str:
    """The checks that hold for any subset of rows: finite, actions, ranges, rewards (`ends`: see
    `range_problem`)."""
    return finite_problem(t) or range_problem(t, task, ends) or reward_problem(t, task)


def tuples_problem(t: TupleArrays, task: TaskSpec) -> tuple[str, EpisodeIndex | None]:
    """Every content check on whole episodes from episode 0; also the episode index when ids count up."""
    if t.n_dims != task.n_dims:
        return f"states have {t.n_dims} values, task {task.id} has {task.n_dims} variables", None
    problem, index = structure_problem(t)
    if problem or index is None:
        return problem, index
    ends = index.first_row + index.length - 1
    return values_problem(t, task, ends) or ending_problem(t, task), index


DYNAMICS_ATOL = 1e-9
"""How far a recorded next state may be from the physics recomputed here (only rounding differs: NumPy may
vectorize `cos` differently for one car than for many)."""


def dynamics_problem(t: TupleArrays, task: TaskSpec, rows: np.ndarray) -> str:
    """The first of `rows` whose next_state is not what the task's own physics gives from its state and
    action ('' for a task whose physics timbrel does not know: `knows_dynamics`)."""
    rows = np.asarray(rows, dtype=np.int64)
    if rows.size == 0:
        return ""
    expected = tasks.next_states(task, t.state[rows], t.action[rows].astype(np.int64))
    if expected is None:
        return ""
    bad = _first(np.abs(expected - t.next_state[rows]) > DYNAMICS_ATOL)
    if bad is None:
        return ""
    return f"next_state does not follow task {task.id}'s dynamics at {at_row(t, int(rows[bad]))}"


def knows_dynamics(task: TaskSpec) -> bool:
    """Whether `dynamics_problem` can prove tuples belong to `task`: a built-in task whose physics timbrel
    has, exactly as built in (a task from elsewhere may follow physics that are not ours)."""
    return tasks.next_states(task, np.zeros((0, task.n_dims)), np.zeros(0, dtype=np.int64)) is not None


def counts_problem(index: EpisodeIndex, m: Manifest) -> str:
    """Episodes, lengths and goals of the tuples against the manifest's."""
    lengths = tuple(int(n) for n in index.length)
    if lengths != m.episode_lengths:
        pairs = zip(lengths, m.episode_lengths, strict=False)
        bad = next((i for i, (a, b) in enumerate(pairs) if a != b), min(len(lengths), m.episodes))
        return (
            f"episode {bad} lengths differ from the manifest "
            f"({len(lengths)} episodes, {sum(lengths)} tuples in the file; {m.episodes} episodes, "
            f"{m.transitions} tuples in the manifest)"
        )
    goals = tuple(bool(g) for g in index.goal)
    if goals != m.episode_goals:
        bad = next(i for i, (a, b) in enumerate(zip(goals, m.episode_goals, strict=True)) if a != b)
        return f"goals differ from the manifest (episode {bad}: {goals[bad]} in the file)"
    return ""


def declared_counts_problem(m: Manifest) -> str:
    """The `counts` the manifest file holds against what its episode lists add up to ('' if they agree)."""
    if m.declared_counts is None or m.declared_counts == m.counts:
        return ""
    key = next(k for k in m.counts if m.declared_counts.get(k) != m.counts[k])
    return (
        f"its counts say {m.declared_counts[key]} {key}, its episode lists {m.counts[key]} "
        "(the manifest was edited)"
    )


def _task_difference(a: TaskSpec, b: TaskSpec) -> str:
    da, db = a.to_dict(), b.to_dict()
    keys = [k for k in da if k != "description" and da[k] != db.get(k)]
    return f"task {a.id}" if a.id != b.id else f"task {a.id} with another {keys[0]}"


def own_counts(index: EpisodeIndex) -> dict[str, int]:
    """Episodes, transitions and goals of an episode index, keyed as a file's metadata keys them."""
    return {"episodes": len(index), "transitions": int(index.length.sum()), "goals": int(index.goal.sum())}


def meta_problem(meta: FileMeta, m: Manifest, counts: dict[str, int] | None) -> str:
    """The task and agent a file stores about itself against the manifest's, and the counts it stores
    against `counts` (the manifest's, or the file's own tuples'; None: not compared)."""
    if meta.task is not None and meta.task != m.task:
        return (
            f"the file was recorded as {_task_difference(meta.task, m.task)} (its metadata), "
            f"the manifest says task {m.task.id}"
        )
    if meta.agent is not None and meta.agent != m.agent:
        return f"the file was recorded by agent {meta.agent} (its metadata), the manifest says {m.agent}"
    for key, value in (meta.counts or {}).items():
        if counts is not None and key in counts and counts[key] != value:
            return f"its metadata counts {value} {key}, where it should count {counts[key]}"
    return ""


def differing_rows(a: TupleArrays, b: TupleArrays) -> np.ndarray:
    """Rows (of the shorter copy) where the two copies differ in any column."""
    n = min(len(a), len(b))
    differs = np.zeros(n, dtype=bool)
    for name, col in a.columns().items():
        x, y = col[:n], getattr(b, name)[:n]
        ne = x != y
        differs |= ne.any(axis=1) if ne.ndim == 2 else ne
    return np.flatnonzero(differs)


def difference_problem(a: TupleArrays, b: TupleArrays) -> str:
    """Where two copies of the tuples differ ('' if they are identical), naming the first rows."""
    rows = differing_rows(a, b)
    if rows.size == 0 and len(a) == len(b):
        return ""
    if rows.size == 0:
        shorter = min(len(a), len(b))
        return f"one copy holds {len(a)} tuples, the other {len(b)}, identical over the first {shorter}"
    named = ", ".join(f"episode {int(a.episode[r])} step {int(a.step[r])}" for r in rows[:3])
    more = f" and {rows.size - 3} more rows" if rows.size > 3 else ""
    return f"they differ at {named}{more}"


def copy_problem(t: TupleArrays, meta: FileMeta, m: Manifest, against_manifest: bool = True) -> str:
    """Every check of one copy of the tuples: the task and agent of the file's own metadata, the content,
    and the counts, against the manifest's (`against_manifest`) or else against the counts the file stores
    about itself (a copy that does not hold what it says it holds was altered)."""
    problem = meta_problem(meta, m, None)
    if problem:
        return problem
    problem, index = tuples_problem(t, m.task)
    if problem or index is None:
        return problem
    if not against_manifest:
        return meta_problem(meta, m, own_counts(index))
    return meta_problem(meta, m, m.counts) or counts_problem(index, m)
