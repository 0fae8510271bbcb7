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

from typing import Any

import numpy as np

from pipeline.agents.base import check_memory
from pipeline.agents.fitted_rmax import rebuild
from pipeline.agents.fitted_rmax.acting import NO_SOURCE, ActParams, q_all, q_one, scaled_state
from pipeline.agents.fitted_rmax.averager import (
    Lists,
    heap_room,
    heap_size,
    nearest_first,
    reach_bound,
    repack_lists,
)
from pipeline.agents.fitted_rmax.compact import empty_compact_rows, repack
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig, planning_bounds, wrapping
from pipeline.agents.fitted_rmax.farindex import empty_far_index, grow_far_index
from pipeline.agents.fitted_rmax.grid import StateGrid
from pipeline.agents.fitted_rmax.guard import (
    Guard,
    GuardLog,
    RelevanceNote,
    drop_goal_contradictions,
    guard_of,
)
from pipeline.agents.fitted_rmax.influence import empty_influence, grow_influence
from pipeline.agents.fitted_rmax.memory import model_bytes
from pipeline.agents.fitted_rmax.own_instances import ActionInstances, Observed
from pipeline.agents.fitted_rmax.plain import Plain
from pipeline.agents.fitted_rmax.planner import PlannerModel
from pipeline.agents.fitted_rmax.rebuild import StepRows, UpdateParams, dense_scratch
from pipeline.agents.fitted_rmax.relevance import RelevanceConfig, RelevantSources
from pipeline.agents.fitted_rmax.rows import InstanceArrays, RowStats, SourceRows
from pipeline.agents.fitted_rmax.source_pool import SourcePool
from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.tasks.spec import TaskSpec

DENSE_BYTES = 64 * 2**20
"""Grids whose nearest-first lists alone would take at most this much are allocated whole at once."""
FETCH_ROWS = 4096
"""Rows whose source instances are asked for in one query: the answer's arrays (20 instances a row) and
their copies stay tens of MiB where a first fill of every row at once took hundreds."""


def _check_memory(task: TaskSpec, cfg: FittedRMaxConfig, with_source: bool) -> None:
    """Refuse, in one line, a model whose tables would not fit in memory."""
    points = "x".join(map(str, cfg.grid(task)))
    check_memory(
        model_bytes(task, cfg, with_source),
        f"a Fitted R-MAX grid of {points} points x {task.n_actions} actions "
        f"(with {cfg.max_included} instances per point, {cfg.max_source_instances} from the source)",
        "use fewer grid points (--set grid_points=K, --set points.NAME=K), a larger min_fraction or a "
        "smaller max_source_instances",
    )


class FittedModel:
    """phi^S and phi^X over a grid for every action, rows kept up to date incrementally."""

    def __init__(self, task: TaskSpec, cfg: FittedRMaxConfig, source: InstanceSource | None = None) -> None:
        _check_memory(task, cfg, source is not None)
        self.task, self.cfg, self.source = task, cfg, source
        self.bounds = planning_bounds(task, cfg)  # refuses undiscounted planning of positive rewards
        self._low, self._span = task.low, task.high - task.low
        # What `rebuild` is given past INSERT, where it reads no instance.
        self._no_instance = tuple(
            Observed(state=self._low, next_state=self._low, reward=0.0, terminated=False)
        )
        self.grid = StateGrid(cfg.grid(task), wrapping(task, cfg))
        g = self.grid
        n, na, k = self.grid.size, task.n_actions, cfg.max_included
        self.b2 = cfg.breadth**2
        self.data = [ActionInstances(task.n_dims) for _ in range(na)]
        self._generations = [d.generation for d in self.data]  # of `data` when `_plain` was made
        # Nearest-first lists where instances reach (`averager.Lists`, action a's row a of each table):
        # per action a heap of extents, grown (and repacked) on demand.
        self.lst_slot = np.full((na, n), -1, dtype=np.int64)
        self.lst_cap = np.zeros((na, n), dtype=np.int64)
        self.lst_used = np.zeros(na, dtype=np.int64)
        self.lst_idx = [np.zeros(0, dtype=np.int32) for _ in range(na)]  # instance numbers
        self.lst_dist = [np.full(0, np.inf) for _ in range(na)]
        self._reach = reach_bound(g.points, self.b2, cfg.min_weight, g.period)
        self.cnt = np.zeros((na, n), dtype=np.int64)
        self.wsum = np.zeros((na, n))
        self.reach2 = np.full((na, n), np.inf)
        self._far = 1 << task.n_dims  # far entries a dense row being rebuilt can hold; grows on demand
        self.far = empty_far_index(n)  # far predecessors by target, blocks where a target has any
        self.row_stats = RowStats(
            pterm=np.zeros((na, n)), rew=np.zeros((na, n)), known=np.zeros((na, n), dtype=np.bool_),
            nsrc=np.zeros((na, n), dtype=np.int64),
        )  # fmt: skip
        self.inf = empty_influence(n, self.grid.width, na)  # allocated where rows lead, grown on demand
        # One heap, an extent of it per state whose rows have entries, grown (and repacked) on demand.
        self.rows = empty_compact_rows(n, na)
        self.fetched, self.src_pool = self._source_tables(source is not None)
        # The rows being rebuilt, those that changed for planning (`rebuild.update_rows`).
        self._step = StepRows(
            xs=np.zeros(n, np.int64), changed=np.zeros(n, np.int64), replan=np.zeros(n, np.bool_)
        )
        self._dense = dense_scratch(min(self._reach, n), g.width, self._far)  # for the rows of one step
        self._plain: Plain | None = None
        self._mdp: PlannerModel | None = None  # the planner's, kept until an array grows
        self._short = np.zeros(na, dtype=np.bool_)  # acting: which actions' own weight is short
        self.guard = guard_of(cfg.transfer_guard) if source is not None else Guard()
        self.guard_log = GuardLog()
        self.relevance: RelevantSources | None = None
        if source is not None and self.guard.relevance:
            rel = RelevanceConfig(explore=self.guard.explore)
            self.relevance = RelevantSources(
                source, task, cfg.breadth, cfg.max_source_instances, rel, cfg.grid(task)
            )
            self.source = self.relevance
            self.note_relevance()
        if self._reach >= n or n * na * k * 16 <= DENSE_BYTES:
            self._allocate_all()
        if source is not None:
            for a in range(na):
                self._rebuild(a, np.arange(n, dtype=np.int64))

    def _source_tables(self, with_source: bool) -> tuple[SourceRows, SourcePool]:
        """Empty tables of the source instances each row fetches, and the pool they index."""
        na, n = self.task.n_actions, self.grid.size
        s = max(self.cfg.max_source_instances, 1) if with_source else 1
        fetched = SourceRows(
            cnt=np.full((na, n), -1 if with_source else 0, dtype=np.int64),
            idx=np.zeros((na, n, s), dtype=np.int32),  # into the pool: each distinct instance once
            round=np.ones(na, dtype=np.int64),
        )
        return fetched, SourcePool(self.task.n_dims)

    def take_source(self, source: InstanceSource) -> None:
        """Transfer from `source` from now on (a model built without one): every row is rebuilt with the
        source instances where own weight is short, as a model built with it would have it after the
        same own instances (the caller re-plans everywhere)."""
        if self.source is not None:
            raise ValueError("this Fitted R-MAX model already transfers from a source")
        _check_memory(self.task, self.cfg, True)
        self._plain = self._mdp = None  # they hold the tables replaced here; `UpdateParams.has_source`
        self.fetched, self.src_pool = self._source_tables(True)
        self.source = source
        self.guard = guard_of(self.cfg.transfer_guard)
        for a in range(self.task.n_actions):
            self._rebuild(a, np.arange(self.grid.size, dtype=np.int64))

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the plain tuples: they hold views of the tables, which a pickle copies."""
        state = self.__dict__.copy()
        state["_plain"] = state["_mdp"] = None
        return state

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
        d = self.data[action]
        inst = d.claim()
        if d.generation != self._generations[action]:
            self._plain = None  # an array grew
        self._reserve_lists(action, min(self._reach, self.grid.size))
        obs = Observed(
            np.asarray(state, np.float64), np.asarray(next_state, np.float64), float(reward), bool(term)
        )
        changed = self._update(action, rebuild.INSERT, 0, inst, tuple(obs))
        if self.relevance is not None and self.source is not None:
            points = self.relevance.observe(obs.state, action, obs.reward, obs.next_state, obs.terminated)
            if len(points):
                changed = np.union1d(changed, self._refetch(action, points))
        return changed

    def _refetch(self, a: int, xs: np.ndarray) -> np.ndarray:
        """Ask the source again for the rows (x, a), x in xs, that may use it (relevance changed which
        sources they may use); return the rows that changed for planning."""
        xs = xs[self.wsum[a, xs] < self.cfg.threshold]
        if len(xs) == 0:
            return xs
        self.fetched.cnt[a, xs] = -1
        self.guard_log.rebuilt += len(xs)
        return self._rebuild(a, xs)

    def note_relevance(self) -> None:
        """The relevance part's decisions, into the guard's log."""
        rel = self.relevance
        if rel is None:
            return
        dropped, held, explained = rel.summary()
        self.guard_log.relevance = RelevanceNote(
            names=list(rel.set.names), regions=rel.n_regions * self.task.n_actions,
            dropped=[int(v) for v in dropped], held=[int(v) for v in held],
            explained=[float(v) for v in explained], ends=[bool(v) for v in rel.shows_end],
        )  # fmt: skip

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
        self._plain = None

    def _lists(self, a: int) -> Lists:
        """Action a's lists: views of row a of the tables, and its heap."""
        return Lists(
            slot=self.lst_slot[a], cap=self.lst_cap[a], idx=self.lst_idx[a], dist=self.lst_dist[a],
            cnt=self.cnt[a], wsum=self.wsum[a], reach2=self.reach2[a], used=self.lst_used[a : a + 1],
            k=self.cfg.max_included,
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
        chunk, changed = self._dense.P.shape[0], []
        for start in range(0, len(xs), chunk):
            part = xs[start : start + chunk]
            self._step.xs[: len(part)] = part
            changed.append(self._update(a, rebuild.START, len(part)))
        return np.concatenate(changed) if changed else np.zeros(0, dtype=np.int64)

    def _update(self, a: int, phase: int, m: int, inst: int = -1, obs: tuple | None = None) -> np.ndarray:
        """`rebuild.update_rows` from `phase` on, making room or fetching source instances where it stops."""
        while True:
            phase, m, u, v = self._update_rows(a, phase, m, inst, obs or self._no_instance)
            if phase == rebuild.DONE:
                return self._step.changed[:u].copy()
            self._make_room(a, phase, m, u, v)

    def _update_rows(self, a: int, phase: int, m: int, inst: int, obs: tuple) -> tuple[int, int, int, int]:
        """One `rebuild.update_rows` call. Its own method: no name in `_update` keeps the tables alive
        while `_make_room` replaces one, so that the old one is freed before the next grows (a lower
        peak)."""
        p = self.plain()
        return rebuild.update_rows(
            phase, a, m, inst, obs, p.lists[a], p.own[a], p.buckets[a], p.fetched, p.pool, p.grid, p.stats,
            p.rows, p.inf, p.far, p.dense, p.step, p.update,
        )  # fmt: skip

    def _make_room(self, a: int, phase: int, m: int, u: int, v: int) -> None:
        """What `rebuild.update_rows` stopped for: grow that table (or fetch), so that it can resume."""
        self._plain = self._mdp = None  # first: they hold the tables about to be replaced
        if phase == rebuild.FETCH:
            self._fetch_source(a, self._step.xs[:m])
        elif phase == rebuild.BUILD:  # a far list overflowed
            self._far *= 2
            self._dense = dense_scratch(self._dense.P.shape[0], self.grid.width, self._far)
        elif phase == rebuild.FAR:
            self.far = grow_far_index(self.far, u, v)
        elif phase == rebuild.COMPACT:
            self._grow_rows(u)
        elif phase == rebuild.INFLUENCE:
            self.inf = grow_influence(self.inf, u)

    def plain(self) -> Plain:
        """The model's structures as the compiled calls take them, made anew after an array grew."""
        if self._plain is None:
            c, na = self.cfg, self.task.n_actions
            update = UpdateParams(
                b2=self.b2, min_fraction=c.min_fraction, min_weight=c.min_weight, threshold=c.threshold,
                max_src=c.max_source_instances, has_source=self.source is not None, low=self._low,
                span=self._span, cells=self.data[0].cells, gamma=self.bounds.gamma,
            )  # fmt: skip
            act = ActParams(
                b2=self.b2, min_fraction=c.min_fraction, min_weight=c.min_weight, threshold=c.threshold,
                v_max=self.bounds.v_max, k_cap=c.max_included, gamma=self.bounds.gamma,
                period=self.grid.period,
            )  # fmt: skip
            self._plain = Plain(
                lists=tuple(tuple(self._lists(a)) for a in range(na)),
                own=tuple(tuple(d.instances()) for d in self.data),
                buckets=tuple(tuple(d.index.arrays()) for d in self.data),
                fetched=tuple(self.fetched), pool=tuple(self.src_pool.arrays()),
                grid=tuple(self.grid.arrays()), stats=tuple(self.row_stats), rows=tuple(self.rows),
                inf=tuple(self.inf), far=tuple(self.far), dense=tuple(self._dense), step=tuple(self._step),
                update=tuple(update), act=tuple(act),
            )  # fmt: skip
            self._generations = [d.generation for d in self.data]
        return self._plain

    def _grow_rows(self, end: int) -> None:
        """Make the rows' heap at least `end` entries long (at least double what is in use), repacking
        it: extents in state order (neighbours close in memory), without the stretches left behind."""
        rows = self.rows
        size = heap_size(int(rows.ext_cap.sum()), end - int(rows.used[0]))
        row_idx, row_p, row_off = np.zeros(size, np.int32), np.zeros(size), np.zeros(size, np.int32)
        rows.used[0] = repack(rows, row_idx, row_p, row_off)
        self.rows = rows._replace(row_idx=row_idx, row_p=row_p, row_off=row_off)

    def mdp(self) -> PlannerModel:
        """The arrays the planner reads (see `planner.py`), kept until one of them grows."""
        if self._mdp is None:
            self._mdp = PlannerModel(rows=self.rows, inf=self.inf, far=self.far)
        return self._mdp

    def _fetch_source(self, a: int, xs: np.ndarray) -> None:
        """Fetch (once) the source instances of rows whose own weight is short of the threshold."""
        assert self.source is not None
        cnt = self.fetched.cnt
        need = xs[(cnt[a, xs] < 0) & (self.wsum[a, xs] < self.cfg.threshold)]
        if len(need) == 0 or self.cfg.max_source_instances == 0:
            cnt[a, need] = 0
            return
        self._plain = None  # the pool may grow
        for start in range(0, len(need), FETCH_ROWS):  # the answers' arrays for a few rows at a time
            self._fetch_rows(a, need[start : start + FETCH_ROWS])

    def _fetch_rows(self, a: int, xs: np.ndarray) -> None:
        assert self.source is not None
        at = self.task.unscale(self.grid.states[xs])
        nb_ = self.source.neighbours(at, a, self.cfg.max_source_instances)
        self.guard_log.fetched += int(nb_.valid.sum())
        nb_ = self._guarded(at, nb_, count=True)
        k, valid = nb_.valid.shape[1], nb_.valid
        states, delta = self._scaled(nb_.states, nb_.next_states)
        idx = np.zeros(valid.shape, dtype=np.int32)
        idx[valid] = self.src_pool.add(states[valid], delta[valid], nb_.rewards[valid], nb_.terminated[valid])
        self.fetched.idx[a, xs, :k] = idx
        self.fetched.round[a] = nb_.round_size
        # Padded arrays: valid entries come first (in the source's order), so the count is the number valid.
        self.fetched.cnt[a, xs] = valid.sum(axis=1)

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
        self.fetched.cnt[:] = 0
        self._plain = None  # `UpdateParams.has_source`
        for a in range(self.task.n_actions):
            self._rebuild(a, np.arange(self.grid.size, dtype=np.int64))

    # --- the model at a continuous state --------------------------------------
    def evaluate(self, state: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Q(s, a) for every action at the actual state s: unknown actions are worth V_max."""
        c, g, p = self.cfg, self.grid, self.plain()
        cells = self.data[0].cells
        out, short, state = np.empty(self.task.n_actions), self._short, np.asarray(state, np.float64)
        low, span = self._low, self._span
        q_all(state, low, span, p.own, p.buckets, cells, V, g.points, g.strides, p.act, out, short)
        if self.source is None or c.max_source_instances == 0 or not short.any():
            return out
        q = scaled_state(state, self._low, self._span, g.period)
        for a in map(int, np.flatnonzero(short)):
            # Own weight is short of the threshold: only now ask the source (the same answer as
            # asking first, without a k-d tree query per action and step once own data suffice).
            src = tuple(self._source_at(state, a))
            max_src, round_size = c.max_source_instances, int(self.fetched.round[a])
            out[a] = q_one(
                q, p.own[a], p.buckets[a], cells, src, V, g.points, g.strides, p.act, max_src, round_size
            )[0]
        return out

    def _source_at(self, state: np.ndarray, a: int) -> InstanceArrays:
        assert self.source is not None
        k = self.cfg.max_source_instances
        if k == 0:
            return NO_SOURCE
        at = np.asarray(state, dtype=np.float64)[None, :]
        nb_ = self._guarded(at, self.source.neighbours(at, a, k))
        self.fetched.round[a] = nb_.round_size
        valid = nb_.valid[0]
        states, delta = self._scaled(nb_.states[0][valid], nb_.next_states[0][valid])
        return InstanceArrays(
            state=states,
            delta=delta,
            reward=nb_.rewards[0][valid].astype(np.float64),
            term=nb_.terminated[0][valid].astype(np.bool_),
        )

    def _scaled(self, states: np.ndarray, next_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw instances' scaled states and effects as `own_instances.store_instance` keeps them (a
        variable that wraps: the state modulo 1, the effect the shorter way round)."""
        scaled = self.task.scale(states)
        delta = self.task.scale(next_states) - scaled
        wraps = self.grid.period > 0
        if wraps.any():
            scaled[..., wraps] %= 1.0
            scaled[..., wraps] = np.where(scaled[..., wraps] >= 1.0, 0.0, scaled[..., wraps])
            delta[..., wraps] -= np.floor(delta[..., wraps] + 0.5)
        return scaled, delta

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
                    self.grid.period,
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
            self.row_stats.known[a] = False
            self._rebuild(a, np.arange(self.grid.size, dtype=np.int64))

    # --- statistics ---------------------------------------------------------------
    def stats(self) -> dict[str, float]:
        """Fraction of (x, a) known, rows using source data, source instances in use."""
        known, nsrc = self.row_stats.known, self.row_stats.nsrc
        self.note_relevance()
        return {
            "known_fraction": float(known.mean()),
            "source_rows": float((nsrc > 0).sum()),
            "source_instances": float(nsrc.sum()),
        }
