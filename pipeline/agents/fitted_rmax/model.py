"""The fitted model over the grid: instances per action, the per-(x, a) lists, the rows, source instances.

`FittedModel.add` takes one observed instance, updates the nearest-first
lists of the grid points it reaches (`averager.insert_instance`), rebuilds
only those rows (`rows.build_rows`), all in one compiled call that stops
where a table must grow (`rebuild.py`), and returns the grid states whose
rows changed for planning. `evaluate` is the model at an arbitrary
continuous state (Algorithm 1, line 7; `acting.py`). `rebuild_from_scratch` recomputes every row by
brute force: the naive reference of the tests and of `timbrel bench agent`.

Source instances (TIMBREL) come from an `InstanceSource`, only for rows whose
own weight is below the threshold, nearest first, at most
`max_source_instances`; they are fetched lazily once per (x, a) (the source
data never change), kept once each in a `SourcePool` that the rows index,
and drop out by themselves as own weight grows.
"""

from __future__ import annotations

import numpy as np

from pipeline.agents.base import check_memory
from pipeline.agents.fitted_rmax import rebuild
from pipeline.agents.fitted_rmax.acting import NO_SOURCE, q_all, q_one
from pipeline.agents.fitted_rmax.averager import (
    Lists,
    heap_room,
    heap_size,
    nearest_first,
    reach_bound,
    repack_lists,
)
from pipeline.agents.fitted_rmax.compact import CompactRows, repack
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.agents.fitted_rmax.farindex import empty_far_index, grow_far_index
from pipeline.agents.fitted_rmax.grid import StateGrid
from pipeline.agents.fitted_rmax.guard import Guard, GuardLog, drop_goal_contradictions, guard_of
from pipeline.agents.fitted_rmax.influence import empty_influence, grow_influence
from pipeline.agents.fitted_rmax.memory import model_bytes
from pipeline.agents.fitted_rmax.own_instances import ActionInstances
from pipeline.agents.fitted_rmax.planner import PlannerModel
from pipeline.agents.fitted_rmax.rebuild import dense_scratch
from pipeline.agents.fitted_rmax.source_pool import SourcePool
from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.tasks.spec import TaskSpec

DENSE_BYTES = 64 * 2**20
"""Grids whose nearest-first lists alone would take at most this much are allocated whole at once."""
FETCH_ROWS = 4096
"""Rows whose source instances are asked for in one query: the answer's arrays (20 instances a row) and
their copies stay tens of MiB where a first fill of every row at once took hundreds."""


class FittedModel:
    """phi^S and phi^X over a grid for every action, rows kept up to date incrementally."""

    def __init__(self, task: TaskSpec, cfg: FittedRMaxConfig, source: InstanceSource | None = None) -> None:
        points = "x".join(map(str, cfg.points(task)))
        check_memory(
            model_bytes(task, cfg, source is not None),
            f"a Fitted R-MAX grid of {points} points x {task.n_actions} actions "
            f"(with {cfg.max_included} instances per point, {cfg.max_source_instances} from the source)",
            "use fewer --set position_points / velocity_points, a larger min_fraction or a smaller "
            "max_source_instances",
        )
        self.task, self.cfg, self.source = task, cfg, source
        self._low, self._span = task.low, task.high - task.low
        self._no_instance = (self._low, self._low, self._low, self._span, 0.0, False)  # `rebuild` past INSERT
        self.grid = StateGrid(cfg.points(task))
        g = self.grid
        self._grid = (g.states, g.index, g.points, g.strides, g.neighbours, g.center)
        n, na, k = self.grid.size, task.n_actions, cfg.max_included
        self.b2 = cfg.breadth**2
        self.data = [ActionInstances(task.n_dims) for _ in range(na)]
        # Nearest-first lists where instances reach (`averager.Lists`): per action a heap of extents,
        # grown (and repacked) on demand.
        self.lst_slot = np.full((na, n), -1, dtype=np.int64)
        self.lst_cap = np.zeros((na, n), dtype=np.int64)
        self.lst_used = np.zeros(na, dtype=np.int64)
        self.lst_idx = [np.zeros(0, dtype=np.int32) for _ in range(na)]  # instance numbers
        self.lst_dist = [np.full(0, np.inf) for _ in range(na)]
        self._reach = reach_bound(g.points, self.b2, cfg.min_weight)
        self.cnt = np.zeros((na, n), dtype=np.int64)
        self.wsum = np.zeros((na, n))
        self.reach2 = np.full((na, n), np.inf)
        self._far = 1 << task.n_dims  # far entries a dense row being rebuilt can hold; grows on demand
        self.rev = empty_far_index(n)  # far predecessors by target, blocks where a target has any
        self.pterm = np.zeros((na, n))
        self.rew = np.zeros((na, n))
        self.known = np.zeros((na, n), dtype=np.bool_)
        self.nsrc = np.zeros((na, n), dtype=np.int64)
        self.inf = empty_influence(n, self.grid.width, na)  # allocated where rows lead, grown on demand
        # Compact rows (`compact.CompactRows`): one heap, an extent of it per state whose rows have
        # entries, grown (and repacked) on demand.
        self.row_start = np.zeros((n, na), dtype=np.int64)
        self.row_ext = np.full(n, -1, dtype=np.int64)
        self.row_cap = np.zeros(n, dtype=np.int64)
        self.row_used = np.zeros(1, dtype=np.int64)
        self.row_idx: np.ndarray = np.zeros(0, dtype=np.int32)
        self.row_p: np.ndarray = np.zeros(0)
        self.row_off: np.ndarray = np.zeros(0, dtype=np.int32)
        self.row_n = np.zeros((n, na), dtype=np.int64)
        self.pself = np.zeros((n, na))
        self.qrew = np.zeros((n, na))
        self.qknown = np.zeros((n, na), dtype=np.bool_)
        s = max(cfg.max_source_instances, 1) if source is not None else 1
        shape = (na, n, s)
        self.src_cnt = np.full((na, n), -1 if source is not None else 0, dtype=np.int64)
        self.src_idx = np.zeros(shape, dtype=np.int32)  # into the pool: each distinct instance once
        self.src_pool = SourcePool(task.n_dims)
        self.src_round = np.ones(na, dtype=np.int64)  # per action: the source's `Neighbours.round_size`
        self._source_arrays = (self.src_cnt, self.src_idx, *self.src_pool.arrays(), self.src_round)
        self._changed = np.zeros(n, dtype=np.int64)  # the rows being rebuilt (`rebuild.update_rows`)
        self._out = np.zeros(n, dtype=np.int64)  # those that changed for planning
        self._replan = np.zeros(n, dtype=np.bool_)
        self._dense = dense_scratch(min(self._reach, n), g.width, self._far)  # for the rows of one step
        self._tables: tuple | None = None  # the update's arrays as tuples, rebuilt when one grows
        self._mdp: PlannerModel | None = None  # likewise the planner's
        self._datas: tuple | None = None  # and acting's (`ActionInstances.arrays()` by action)
        self._short = np.zeros(na, dtype=np.bool_)  # acting: which actions' own weight is short
        self.guard = guard_of(cfg.transfer_guard) if source is not None else Guard()
        self.guard_log = GuardLog()
        if self._reach >= n or n * na * k * 16 <= DENSE_BYTES:
            self._allocate_all()
        if source is not None:
            for a in range(na):
                self._rebuild(a, np.arange(n, dtype=np.int64))

    def _allocate_all(self) -> None:
        """Every grid point's nearest-first lists at once, block x for point x: where one instance
        reaches every point (no `min_weight`) or the grid is small, pools save nothing, and the grid's
        own order keeps neighbours close in memory. (The heaps of the rows and the predecessor lists
        grow on demand, repacked in state order as they grow.)"""
        n, k = self.grid.size, self.cfg.max_included
        for a in range(self.task.n_actions):  # every list its whole extent, in the grid's order
            self._reserve_lists(a, n)
            self.lst_slot[a], self.lst_cap[a], self.lst_used[a] = np.arange(n) * k, k, n * k

    # --- learning ------------------------------------------------------------
    def add(
        self, state: np.ndarray, action: int, reward: float, next_state: np.ndarray, term: bool
    ) -> np.ndarray:
        """Add one instance; return the grid states whose rows changed for planning."""
        inst = self.data[action].claim()
        if self._datas is not None and self.data[action].arrays() is not self._datas[action]:
            self._datas = None  # an array grew
        self._reserve_lists(action, min(self._reach, self.grid.size))
        raw = (np.asarray(state, np.float64), np.asarray(next_state, np.float64), self._low, self._span,
               float(reward), bool(term))  # fmt: skip
        return self._update(action, rebuild.INSERT, 0, inst, raw)

    def _reserve_lists(self, a: int, points: int) -> None:
        """Make room in action a's list heap for an instance reaching `points` grid points (each list
        may move); a growing heap is repacked in state order."""
        need = heap_room(self.cfg.max_included, points)
        have, used = self.lst_idx[a].shape[0], int(self.lst_used[a])
        if have - used >= need:
            return
        live = int(self.lst_cap[a].sum())
        size = heap_size(live, need)
        idx, dist = np.zeros(size, np.int32), np.full(size, np.inf)
        self.lst_used[a] = repack_lists(self._lists(a), idx, dist)
        self.lst_idx[a], self.lst_dist[a] = idx, dist
        self._tables = None

    def _lists(self, a: int) -> Lists:
        return Lists(
            self.lst_slot[a], self.lst_cap[a], self.lst_idx[a], self.lst_dist[a], self.cnt[a], self.wsum[a],
            self.reach2[a], self.lst_used[a : a + 1], self.cfg.max_included,
        )  # fmt: skip

    def _rebuild(self, a: int, xs: np.ndarray) -> np.ndarray:
        """Rebuild the rows (x, a), x in xs; return those that changed for planning.

        As many rows at a time as one step rebuilds at most, in the scratch of a step. Every row at
        once (the first fill from a source) took scratch for all of them, `far` entries wide, allocated
        afresh on each call: a call resumed after the far index or a pool grew then compacted zeroed
        rows (at the `original` preset 80% of the rows a source filled had no entries).
        """
        if self.source is not None:
            self._fetch_source(a, xs)
        chunk, changed = self._dense[0].shape[0], []
        for start in range(0, len(xs), chunk):
            part = xs[start : start + chunk]
            self._changed[: len(part)] = part
            changed.append(self._update(a, rebuild.START, len(part)))
        return np.concatenate(changed) if changed else np.zeros(0, dtype=np.int64)

    def _update(self, a: int, phase: int, m: int, inst: int = -1, raw: tuple | None = None) -> np.ndarray:
        """`rebuild.update_rows` from `phase` on, making room or fetching source instances where it stops."""
        c = self.cfg
        params = (self.b2, c.min_fraction, c.min_weight, c.threshold, c.max_source_instances,
                  self.source is not None)  # fmt: skip
        lists = (self.lst_slot, self.lst_cap, self.lst_idx[a], self.lst_dist[a], self.cnt, self.wsum,
                 self.reach2, self.lst_used, self.cfg.max_included)  # fmt: skip
        while True:
            # The tables are handed over directly: no name here keeps them alive while `_make_room`
            # replaces one, so that the old one is freed before the next grows (a lower peak).
            phase, m, u, v = rebuild.update_rows(
                phase, a, m, inst, raw or self._no_instance, lists, self.data[a].arrays(),
                self._source_arrays, *self._arrays(), params,
            )  # fmt: skip
            if phase == rebuild.DONE:
                return self._out[:u].copy()
            self._make_room(a, phase, m, u, v)

    def _make_room(self, a: int, phase: int, m: int, u: int, v: int) -> None:
        """What `rebuild.update_rows` stopped for: grow that table (or fetch), so that it can resume."""
        self._tables = self._mdp = None  # first: they hold the tables about to be replaced
        if phase == rebuild.FETCH:
            self._fetch_source(a, self._changed[:m])
        elif phase == rebuild.BUILD:  # a far list overflowed
            self._far *= 2
            self._dense = dense_scratch(self._dense[0].shape[0], self.grid.width, self._far)
        elif phase == rebuild.FAR:
            self.rev = grow_far_index(self.rev, u, v)
        elif phase == rebuild.COMPACT:
            self._grow_rows(u)
        elif phase == rebuild.INFLUENCE:
            self.inf = grow_influence(self.inf, u)

    def _arrays(self) -> tuple[tuple, tuple]:
        """The model's tables and the scratch of one step's rows, as `rebuild.update_rows` takes them."""
        if self._tables is None:
            stats = (self.pterm, self.rew, self.known, self.nsrc)
            rows = self._tables_rows()
            model = (self._grid, stats, rows, tuple(self.inf), tuple(self.rev))
            self._tables = model, (*self._dense, self._changed, self._out, self._replan)
        return self._tables

    def _grow_rows(self, end: int) -> None:
        """Make the rows' heap at least `end` entries long (at least double what is in use), repacking
        it: extents in state order (neighbours close in memory), without the stretches left behind."""
        live = int(self.row_cap.sum())
        size = heap_size(live, end - int(self.row_used[0]))
        arrays = np.zeros(size, np.int32), np.zeros(size), np.zeros(size, np.int32)
        self.row_used[0] = repack(CompactRows(*self._tables_rows()), *arrays)
        self.row_idx, self.row_p, self.row_off = arrays

    def _tables_rows(self) -> tuple[np.ndarray, ...]:
        return (self.row_start, self.row_ext, self.row_cap, self.row_idx, self.row_p, self.row_off,
                self.row_used, self.row_n, self.pself, self.qrew, self.qknown)  # fmt: skip

    def mdp(self) -> PlannerModel:
        """The arrays the planner reads (see `planner.py`), kept until one of them grows."""
        if self._mdp is None:
            self._mdp = PlannerModel(
                self.row_start, self.row_idx, self.row_p, self.row_n, self.pself, self.qrew, self.qknown,
                self.inf.slot, self.inf.p, self.inf.x, self.inf.n, *self.rev[:4],
            )  # fmt: skip
        return self._mdp

    def _fetch_source(self, a: int, xs: np.ndarray) -> None:
        """Fetch (once) the source instances of rows whose own weight is short of the threshold."""
        assert self.source is not None
        need = xs[(self.src_cnt[a, xs] < 0) & (self.wsum[a, xs] < self.cfg.threshold)]
        if len(need) == 0 or self.cfg.max_source_instances == 0:
            self.src_cnt[a, need] = 0
            return
        for start in range(0, len(need), FETCH_ROWS):  # the answers' arrays for a few rows at a time
            self._fetch_rows(a, need[start : start + FETCH_ROWS])
        self._source_arrays = (self.src_cnt, self.src_idx, *self.src_pool.arrays(), self.src_round)

    def _fetch_rows(self, a: int, xs: np.ndarray) -> None:
        assert self.source is not None
        at = self.task.unscale(self.grid.states[xs])
        nb_ = self.source.neighbours(at, a, self.cfg.max_source_instances)
        self.guard_log.fetched += int(nb_.valid.sum())
        nb_ = self._guarded(at, nb_, count=True)
        k, valid = nb_.valid.shape[1], nb_.valid
        states = self.task.scale(nb_.states)
        delta = self.task.scale(nb_.next_states) - states
        idx = np.zeros(valid.shape, dtype=np.int32)
        idx[valid] = self.src_pool.add(states[valid], delta[valid], nb_.rewards[valid], nb_.terminated[valid])
        self.src_idx[a, xs, :k] = idx
        self.src_round[a] = nb_.round_size
        # Padded arrays: valid entries come first (in the source's order), so the count is the number valid.
        self.src_cnt[a, xs] = valid.sum(axis=1)

    def _guarded(self, at: np.ndarray, nb_: Neighbours, count: bool = False) -> Neighbours:
        """The source's answer for the raw states `at` as the guard lets it through (`guard.py`)."""
        if not self.guard.goal:
            return nb_
        nb_, dropped = drop_goal_contradictions(self.task, at, nb_)
        if count:
            self.guard_log.dropped += int(dropped.sum())
        return nb_

    def switch_off_source(self) -> None:
        """Rebuild every row from own data alone and never ask the source again (the guard's `floor`)."""
        self.source = None
        self.src_cnt[:] = 0
        for a in range(self.task.n_actions):
            self._rebuild(a, np.arange(self.grid.size, dtype=np.int64))

    # --- the model at a continuous state --------------------------------------
    def evaluate(self, state: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Q(s, a) for every action at the actual state s: unknown actions are worth V_max."""
        c, g = self.cfg, self.grid
        params = (self.b2, c.min_fraction, c.min_weight, c.threshold, c.v_max)
        if self._datas is None:
            self._datas = tuple(d.arrays() for d in self.data)
        datas = self._datas
        out, short, state = np.empty(self.task.n_actions), self._short, np.asarray(state, np.float64)
        q_all(state, self._low, self._span, datas, V, g.points, g.strides, params, c.max_included, out, short)
        if self.source is None or c.max_source_instances == 0 or not short.any():
            return out
        q = (state - self._low) / self._span
        for a in map(int, np.flatnonzero(short)):
            # Own weight is short of the threshold: only now ask the source (the same answer as
            # asking first, without a k-d tree query per action and step once own data suffice).
            src = self._source_at(state, a)
            cap = (c.max_source_instances, int(self.src_round[a]))
            out[a] = q_one(q, datas[a], src, V, g.points, g.strides, params, cap, c.max_included)[0]
        return out

    def _source_at(self, state: np.ndarray, a: int) -> tuple[np.ndarray, ...]:
        assert self.source is not None
        k = self.cfg.max_source_instances
        if k == 0:
            return NO_SOURCE
        at = np.asarray(state, dtype=np.float64)[None, :]
        nb_ = self._guarded(at, self.source.neighbours(at, a, k))
        self.src_round[a] = nb_.round_size
        valid = nb_.valid[0]
        states = self.task.scale(nb_.states[0][valid])
        delta = self.task.scale(nb_.next_states[0][valid]) - states
        return (
            states,
            delta,
            nb_.rewards[0][valid].astype(np.float64),
            nb_.terminated[0][valid].astype(np.bool_),
        )

    # --- the naive reference ----------------------------------------------------
    def rebuild_from_scratch(self) -> None:
        """Recompute every list and row by brute force over all instances (no incremental state)."""
        k = self.cfg.max_included
        for a, d in enumerate(self.data):
            for x in range(self.grid.size):
                idx, dist = np.zeros(k, dtype=np.int64), np.full(k, np.inf)
                inc, total = nearest_first(
                    self.grid.states[x],
                    d.state,
                    d.n,
                    self.b2,
                    self.cfg.min_fraction,
                    self.cfg.min_weight,
                    idx,
                    dist,
                )
                if (inc > 0 or self.lst_slot[a, x] >= 0) and self.lst_cap[a, x] < k:  # a whole extent
                    self._reserve_lists(a, 1)
                    self.lst_slot[a, x], self.lst_cap[a, x] = self.lst_used[a], k
                    self.lst_used[a] += k
                if self.lst_slot[a, x] >= 0:
                    at = self.lst_slot[a, x]
                    self.lst_idx[a][at : at + k], self.lst_dist[a][at : at + k] = idx, dist
                self.cnt[a, x], self.wsum[a, x] = inc, total
                self.reach2[a, x] = -self.b2 * np.log(self.cfg.min_fraction * total) if total > 0 else np.inf
            self.known[a] = False
            self._rebuild(a, np.arange(self.grid.size, dtype=np.int64))

    # --- statistics ---------------------------------------------------------------
    def stats(self) -> dict[str, float]:
        """Fraction of (x, a) known, rows using source data, source instances in use."""
        return {
            "known_fraction": float(self.known.mean()),
            "source_rows": float((self.nsrc > 0).sum()),
            "source_instances": float(self.nsrc.sum()),
        }
