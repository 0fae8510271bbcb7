"""Fitted R-MAX in plain NumPy, the place to start reading: Algorithm 1 of Taylor, Jong & Stone (2008).

The learner as Jong & Stone (2007) describe it, with TIMBREL's source
instances (Section 5). Nothing here is incremental or compiled: every row of the
model is computed from all the instances, and the values by value iteration from
V_max.
The fast learner (`agent.py` and the modules it calls) computes the same model
and the same fixed point; `tests/agents/test_reference.py` holds it to this
module on tiny grids. This module is for reading and for tests: it is not in the
agent registry, and no module of the package imports it (an import-linter
contract in `pyproject.toml`).

The pieces, in the order Algorithm 1 uses them:

1. The state sample X (line 2): a uniform grid over the unit hypercube, each
   variable scaled by its range; phi^X interpolates values multilinearly over
   the 2^k grid corners around a point, clamped to the grid (`interpolation`).
2. The instance averager phi^S (line 15): instance i of action a weighs
   `exp(-(|s - s_i| / b)^2)` at s; taken nearest first (ties by arrival), the
   first instance that adds less than minFraction of the weight so far ends
   the list, and instances below minWeight never count (`averager`).
3. Known or unknown: where the total weight is below the exploration
   threshold, (s, a) is unknown and leads to s_opt, worth V_max (the paper's
   dummy instance of line 4). TIMBREL first tops the weight up with translated
   source instances, in the source's order, a round at a time
   (`ReferenceModel._top_up`).
4. The model (line 16): each included instance predicts its relative effect
   `s + (s'_i - s_i)`, spread over the grid by phi^X; a terminated instance's
   probability goes to s_term, worth 0; R is the weighted mean reward
   (`ReferenceModel.row`).
5. The values (line 17): value iteration over X from V = V_max until the
   Bellman residual is within a tolerance, V bounded below by the value floor,
   successors' values discounted by gamma (1 for the paper's tasks; gamma,
   V_max and the floor from `config.planning_bounds`) (`ReferenceModel.solve`).
6. Acting (line 7): greedy on `Q(s, a) = R(s, a) + gamma sum_x' P(x' | s, a) V(x')`
   computed at the actual continuous state s, ties to the lowest action
   (`ReferenceModel.q`, `ReferenceLearner`).

A variable that wraps (`Variable.period`, its range one period) is a circle
in all of these: its grid values are i / points (i < points), phi^X's cells
reach across the seam, distances and effects go the shorter way round, and
states are taken modulo 1 (`wraps` below: one flag per variable).

What it leaves out: the negative-transfer guard (`guard.py`; this is the
paper's TIMBREL, `transfer_guard = "none"`), `plan_every` and the planner's
caps; how the fast planner gets to the same fixed point (warm sums, exact
self-loops, policy jumps) is in `planner.py` and `jumps.py`.

Example: one instance of action 0 in the middle of a 3x3 grid of mc2d.

>>> from pipeline import tasks
>>> from pipeline.core.agent import Transition
>>> task = tasks.get_spec("mc2d-standard")
>>> cfg = FittedRMaxConfig(grid_points=3, breadth=0.5)
>>> middle = task.unscale(np.array([0.5, 0.5]))
>>> seen = Transition(middle, 0, -1.0, middle + 0.01, False, False)
>>> model = ReferenceModel(task, cfg, [seen])
>>> model.rows.known[4].tolist()  # grid point 4 is the middle one; only action 0 has data
[True, False, False]
>>> V = model.solve(tol=1e-9)
>>> model.greedy(middle, V)  # the unknown actions look better: they lead to s_opt, worth V_max
1
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from pipeline.agents.fitted_rmax.config import FittedRMaxConfig, planning_bounds, wrapping
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec


class Instances(NamedTuple):
    """Instances (s_i, a, r_i, s'_i) of one action a, in scaled units: D^a of Algorithm 1."""

    states: np.ndarray
    """(n, k) s_i."""
    effects: np.ndarray
    """(n, k) s'_i - s_i: what the instance predicts at another state is that state plus this."""
    rewards: np.ndarray
    """(n,) r_i."""
    terminated: np.ndarray
    """(n,) bool: the instance ended its episode (its successor is s_term)."""


class Row(NamedTuple):
    """The model of one (s, a): T(s, a) and R(s, a) over X."""

    known: bool
    """The instances used weigh at least the exploration threshold (else (s, a) leads to s_opt)."""
    weight: float
    """Their total weight (own and source)."""
    reward: float
    """R(s, a): the weighted mean reward (0 where unknown)."""
    successors: np.ndarray
    """(N,) P(x' | s, a) over the grid points x' (zeros where unknown)."""
    terminal: float
    """P(s_term | s, a) (0 where unknown)."""
    n_source: int
    """Source (TIMBREL) instances used (0 where unknown)."""


class Rows(NamedTuple):
    """Every grid point's rows: the fields of `Row` stacked by [x, a] (`successors`: [x, a, x'])."""

    known: np.ndarray
    weight: np.ndarray
    reward: np.ndarray
    successors: np.ndarray
    terminal: np.ndarray
    n_source: np.ndarray


# --- 1. The state sample X and phi^X --------------------------------------------------------


def uniform_grid(points: Sequence[int], wraps: Sequence[bool] = ()) -> np.ndarray:
    """X as an (N, k) array: `points[i]` values in [0, 1] per variable, both ends included (in [0, 1),
    i / points, where it wraps), the last variable varying fastest (grid point x is row x)."""
    wraps = tuple(wraps) or (False,) * len(points)
    axes = [np.arange(n) / (n if w else n - 1) for n, w in zip(points, wraps, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


def interpolation(
    y: np.ndarray, points: Sequence[int], wraps: Sequence[bool] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """phi^X at the scaled point y: the 2^k corners of its grid cell (as grid point numbers) and their
    multilinear weights, which sum to 1. A point outside [0, 1] is clamped to the boundary first: there
    are no values beyond the grid to extrapolate from. Where a variable wraps, y is taken modulo 1 and
    the last cell's upper corner is value 0."""
    n = np.asarray(points)
    w = np.asarray(tuple(wraps) or (False,) * len(points), dtype=bool)
    u = np.where(w, np.mod(y, 1.0) * n, np.clip(y, 0.0, 1.0) * (n - 1))  # in grid steps
    low = np.minimum(np.floor(u).astype(np.int64), np.where(w, n - 1, n - 2))  # the cell's lowest corner
    frac = u - low
    upper = np.array(list(itertools.product((0, 1), repeat=len(n))), dtype=bool)  # (2^k, k) the corners
    # A grid point's number from its integer coordinates, the last variable fastest (as `uniform_grid`).
    strides = np.array([math.prod(points[i + 1 :]) for i in range(len(n))])
    corners = np.where(w, (low + upper) % n, low + upper) @ strides
    weights = np.where(upper, frac, 1.0 - frac).prod(axis=1)
    return corners, weights


# --- 2. The instance averager phi^S ----------------------------------------------------------


def distances(s: np.ndarray, states: np.ndarray, wraps: Sequence[bool] = ()) -> np.ndarray:
    """|s - s_i| for every row s_i of `states`: Euclidean, in scaled units, the shorter way round where a
    variable wraps."""
    diff = states - s
    if any(wraps):
        w = np.asarray(wraps, dtype=bool)
        diff[:, w] -= np.floor(diff[:, w] + 0.5)
    return np.sqrt((diff**2).sum(axis=1))


def gaussian(distance: np.ndarray, cfg: FittedRMaxConfig) -> np.ndarray:
    """An instance's weight at that distance: exp(-(d / b)^2), b the model breadth."""
    return np.exp(-((distance / cfg.breadth) ** 2))


def averager(
    s: np.ndarray, data: Instances, cfg: FittedRMaxConfig, wraps: Sequence[bool] = ()
) -> tuple[np.ndarray, np.ndarray, float]:
    """phi^S at the scaled state s: the instances of `data` that count (indices, nearest first, ties by
    arrival), their weights and the total weight."""
    distance = distances(s, data.states, wraps)
    weight = gaussian(distance, cfg)
    included: list[int] = []
    total = 0.0
    for i in np.argsort(distance, kind="stable"):
        if weight[i] < cfg.min_weight:
            break  # nearest first: every later instance weighs less still
        if total > 0.0 and weight[i] < cfg.min_fraction * total:
            break  # the rest is negligible (minFraction)
        included.append(int(i))
        total += float(weight[i])
    return np.array(included, dtype=np.int64), weight[included], total


def scaled_instances(
    task: TaskSpec, states: ArrayLike, next_states: ArrayLike, rewards: ArrayLike, terminated: ArrayLike
) -> Instances:
    """Instances from n of each in raw task units, every variable scaled by its range (one that wraps
    taken modulo 1, its effect the shorter way round)."""
    s = task.scale(np.asarray(states, dtype=np.float64).reshape(-1, task.n_dims))
    effects = task.scale(np.asarray(next_states, dtype=np.float64).reshape(-1, task.n_dims)) - s
    w = np.array([v.period is not None for v in task.variables], dtype=bool)
    if w.any():
        s[:, w] = np.mod(s[:, w], 1.0)
        effects[:, w] -= np.floor(effects[:, w] + 0.5)
    return Instances(
        s,
        effects,
        np.asarray(rewards, dtype=np.float64).reshape(-1),
        np.asarray(terminated, bool).reshape(-1),
    )


def instances_by_action(task: TaskSpec, transitions: Iterable[Transition]) -> list[Instances]:
    """D^a for every action a, in arrival order. A truncated transition (the step limit) is an ordinary
    instance: only `terminated` sends an instance to s_term."""
    seen = list(transitions)
    by_action = []
    for a in range(task.n_actions):
        ts = [t for t in seen if t.action == a]
        by_action.append(
            scaled_instances(
                task,
                [t.state for t in ts],
                [t.next_state for t in ts],
                [t.reward for t in ts],
                [t.terminated for t in ts],
            )
        )
    return by_action


# --- 3.-6. The model, its values, and acting --------------------------------------------------


class ReferenceModel:
    """The fitted MDP over X from a fixed set of instances (and a source), solved from scratch.

    `rows` is the model of every grid point, `row(s, a)` the model at any scaled state; `solve` gives
    V over X, `q` and `greedy` act on it at a continuous state.
    """

    def __init__(
        self,
        task: TaskSpec,
        cfg: FittedRMaxConfig,
        transitions: Iterable[Transition],
        source: InstanceSource | None = None,
    ) -> None:
        self.task, self.cfg, self.source = task, cfg, source
        self.bounds = planning_bounds(task, cfg)
        self.points = cfg.grid(task)
        self.wraps = wrapping(task, cfg)
        self.X = uniform_grid(self.points, self.wraps)
        self.data = instances_by_action(task, transitions)
        self.rows = self._rows()

    def row(self, s: np.ndarray, a: int) -> Row:
        """The model of (s, a) at the scaled state s (a grid point, or the state the agent acts in)."""
        cfg, n = self.cfg, len(self.X)
        own = self.data[a]
        picked, weight, total = averager(s, own, cfg, self.wraps)
        used = Instances(*(field[picked] for field in own))
        source, source_weight, total = self._top_up(s, a, total)
        if total < cfg.threshold:  # unknown: (s, a) leads to s_opt
            return Row(
                known=False, weight=total, reward=0.0, successors=np.zeros(n), terminal=0.0, n_source=0
            )
        used = Instances(*(np.concatenate(pair) for pair in zip(used, source, strict=True)))
        p = np.concatenate([weight, source_weight]) / total
        successors = np.zeros(n)
        for p_i, effect, terminated in zip(p, used.effects, used.terminated, strict=True):
            if not terminated:  # a terminated instance's probability goes to s_term
                corners, w = interpolation(
                    s + effect, self.points, self.wraps
                )  # the relative effect, by phi^X
                successors[corners] += p_i * w
        return Row(
            known=True,
            weight=total,
            reward=float(p @ used.rewards),
            successors=successors,
            terminal=float(p[used.terminated].sum()),
            n_source=len(source_weight),
        )

    def _top_up(self, s: np.ndarray, a: int, total: float) -> tuple[Instances, np.ndarray, float]:
        """TIMBREL: where own instances weigh less than the threshold, translated source instances near s
        join them, in the source's order, a round (`Neighbours.round_size`) at a time, until the threshold
        is met or the source's at most `max_source_instances` are used up. Returns those used, their
        weights and the new total."""
        k, cfg = self.task.n_dims, self.cfg
        none = Instances(np.zeros((0, k)), np.zeros((0, k)), np.zeros(0), np.zeros(0, dtype=bool))
        if self.source is None or cfg.max_source_instances == 0 or total >= cfg.threshold:
            return none, np.zeros(0), total
        found = self.source.neighbours(self.task.unscale(s)[None, :], a, cfg.max_source_instances)
        valid = found.valid[0]
        source = scaled_instances(
            self.task, found.states[0][valid], found.next_states[0][valid], found.rewards[0][valid],
            found.terminated[0][valid],
        )  # fmt: skip
        weight = gaussian(
            distances(s, source.states, self.wraps), cfg
        )  # no cutoff: the source's order decides
        running = total + np.cumsum(weight)  # the total weight after each instance
        size = found.round_size
        ends = [min(end, len(weight)) for end in range(size, len(weight) + size, size)]  # where rounds end
        used = next((end for end in ends if running[end - 1] >= cfg.threshold), len(weight))
        total = float(running[used - 1]) if used else total
        return Instances(*(field[:used] for field in source)), weight[:used], total

    def _rows(self) -> Rows:
        rows = [[self.row(x, a) for a in range(self.task.n_actions)] for x in self.X]
        return Rows(*(np.array([[getattr(r, f) for r in at_x] for at_x in rows]) for f in Row._fields))

    # --- values -------------------------------------------------------------------------------
    def q_grid(self, V: np.ndarray) -> np.ndarray:
        """(N, A) Q(x, a) = R(x, a) + gamma sum_x' P(x' | x, a) V(x') over X; V_max where (x, a) is
        unknown."""
        r, b = self.rows, self.bounds
        return np.where(r.known, r.reward + b.gamma * (r.successors @ V), b.v_max)

    def backup(self, V: np.ndarray) -> np.ndarray:
        """The Bellman operator: max_a Q(x, a), at least the value floor."""
        return np.maximum(self.bounds.floor, self.q_grid(V).max(axis=1))

    def solve(self, tol: float, max_sweeps: int = 1_000_000) -> np.ndarray:
        """V over X by value iteration from V = V_max, returned once its Bellman residual
        max_x |(BV)(x) - V(x)| is at most `tol`."""
        V = np.full(len(self.X), self.bounds.v_max)
        for _ in range(max_sweeps):
            new = self.backup(V)
            if np.abs(new - V).max() <= tol:
                return V
            V = new
        raise RuntimeError(
            f"value iteration did not reach residual {tol} in {max_sweeps} sweeps; raise max_sweeps"
        )

    # --- acting -------------------------------------------------------------------------------
    def q(self, state: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Q(s, a) for every action at the raw continuous state s, from V over X (Algorithm 1, line 7)."""
        s = self.task.scale(state)
        s = np.where(self.wraps, np.mod(s, 1.0), s) if any(self.wraps) else s
        q = np.empty(self.task.n_actions)
        for a in range(self.task.n_actions):
            row = self.row(s, a)
            q[a] = row.reward + self.bounds.gamma * (row.successors @ V) if row.known else self.bounds.v_max
        return q

    def greedy(self, state: np.ndarray, V: np.ndarray) -> int:
        """argmax_a Q(s, a) at the raw state s; ties go to the lowest action."""
        return int(np.argmax(self.q(state, V)))


class ReferenceLearner:
    """Algorithm 1 as an agent: after every instance, the model anew from all of them and V from scratch.

    Greedy at the actual state, ties to the lowest action; it draws no random numbers. Slow by design
    (a refit and a full value iteration a step): for tiny grids and tests, not for experiments.
    """

    name = "fitted-rmax-reference"

    def __init__(self, task: TaskSpec, cfg: FittedRMaxConfig, source: InstanceSource | None = None) -> None:
        self.task, self.cfg, self.source = task, cfg, source
        self.seen: list[Transition] = []
        self._refit()

    def _refit(self) -> None:
        self.model = ReferenceModel(self.task, self.cfg, self.seen, self.source)
        self.V = self.model.solve(self.cfg.residual)

    def act(self, state: np.ndarray) -> int:
        return self.model.greedy(state, self.V)

    def observe(self, transition: Transition) -> None:
        self.seen.append(transition)  # D^a <- D^a + {(s, a, r, s')}
        self._refit()

    def end_episode(self) -> dict[str, float]:
        return {}

    def params(self) -> dict[str, Any]:
        return self.cfg.to_dict()
