"""The fitted model over the grid: instances per action, the per-(x, a) lists, the rows, source instances.

`FittedModel.add` takes one observed instance, updates the nearest-first
lists of the grid points it reaches (`averager.insert_instance`), rebuilds
only those rows (`rows.build_rows`) and returns the grid states whose rows
changed for planning. `evaluate` is the model at an arbitrary continuous
state (Algorithm 1, line 7). `rebuild_from_scratch` recomputes every row by
brute force: the naive reference of the tests and of `timbrel bench agent`.

Source instances (TIMBREL) come from an `InstanceSource`, only for rows whose
own weight is below the threshold, nearest first, at most
`max_source_instances`; they are fetched lazily once per (x, a) (the source
data never change) and drop out by themselves as own weight grows.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.agents import farindex
from pipeline.agents.averager import Lists, insert_instance, nearest_first, reach_bound, weight
from pipeline.agents.base import check_memory
from pipeline.agents.buckets import ActionInstances, bucket_nearest_first
from pipeline.agents.compact import (
    CompactRows,
    compact_rows,
    empty_influence,
    grow_influence,
    prune_influence,
    update_influence,
)
from pipeline.agents.grid import StateGrid, interpolate
from pipeline.agents.guard import Guard, GuardLog, drop_goal_contradictions, guard_of
from pipeline.agents.memory import model_bytes
from pipeline.agents.planner import PlannerModel
from pipeline.agents.rmax_config import FittedRMaxConfig
from pipeline.agents.rows import (
    InstanceArrays,
    RowGrid,
    RowParams,
    RowStats,
    Stencil,
    build_rows,
    with_source,
)
from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.tasks.spec import TaskSpec

DENSE_BYTES = 64 * 2**20
"""Grids whose nearest-first lists alone would take at most this much are allocated whole at once."""


class FittedModel:
    """phi^S and phi^X over a grid for every action, rows kept up to date incrementally."""

    def __init__(self, task: TaskSpec, cfg: FittedRMaxConfig, source: InstanceSource | None = None) -> None:
        points = "x".join(map(str, cfg.points(task)))
        check_memory(
            model_bytes(task, cfg, source is not None),
            f"a Fitted R-MAX grid of {points} points x {task.n_actions} actions",
            "use fewer --set position_points / velocity_points",
        )
        self.task, self.cfg, self.source = task, cfg, source
        self._low, self._span = task.low, task.high - task.low
        self.grid = StateGrid(cfg.points(task))
        g = self.grid
        self._grid = RowGrid(g.states, g.index, g.points, g.strides)
        n, na, k = self.grid.size, task.n_actions, cfg.max_included
        self.b2 = cfg.breadth**2
        self.data = [ActionInstances(task.n_dims) for _ in range(na)]
        # Nearest-first lists where instances reach (`averager.Lists`): per action a pool, grown on demand.
        self.lst_slot = np.full((na, n), -1, dtype=np.int64)
        self.lst_used = np.zeros(na, dtype=np.int64)
        self.lst_idx = [np.zeros((0, k), dtype=np.int64) for _ in range(na)]
        self.lst_dist = [np.full((0, k), np.inf) for _ in range(na)]
        self._reach = reach_bound(g.points, self.b2, cfg.min_weight)
        self.cnt = np.zeros((na, n), dtype=np.int64)
        self.wsum = np.zeros((na, n))
        self.reach2 = np.full((na, n), np.inf)
        self._far = 1 << task.n_dims  # far entries a dense row being rebuilt can hold; grows on demand
        self.rev_code = np.zeros((n, 4), dtype=np.int64)
        self.rev_p = np.zeros((n, 4))
        self.rev_n = np.zeros(n, dtype=np.int64)
        self.pterm = np.zeros((na, n))
        self.rew = np.zeros((na, n))
        self.known = np.zeros((na, n), dtype=np.bool_)
        self.nsrc = np.zeros((na, n), dtype=np.int64)
        self.inf = empty_influence(n, self.grid.width, na)  # allocated where rows lead, grown on demand
        # Compact rows (`compact.CompactRows`): a pool of blocks by state where rows have entries, its
        # number of blocks and their width grown on demand.
        self.row_slot = np.full(n, -1, dtype=np.int64)
        self.row_used = np.zeros(1, dtype=np.int64)
        self.row_idx: np.ndarray = np.zeros((0, na, 2 << task.n_dims), dtype=np.int32)
        self.row_p: np.ndarray = np.zeros((0, na, 2 << task.n_dims))
        self.row_off: np.ndarray = np.zeros((0, na, 2 << task.n_dims), dtype=np.int32)
        self.row_n = np.zeros((n, na), dtype=np.int64)
        self._rows_cache: CompactRows | None = None
        self.pself = np.zeros((n, na))
        self.qrew = np.zeros((n, na))
        self.qknown = np.zeros((n, na), dtype=np.bool_)
        s = max(cfg.max_source_instances, 1) if source is not None else 1
        shape = (na, n, s)
        self.src_cnt = np.full((na, n), -1 if source is not None else 0, dtype=np.int64)
        self.src_state = np.zeros((*shape, task.n_dims))
        self.src_delta = np.zeros((*shape, task.n_dims))
        self.src_reward = np.zeros(shape)
        self.src_term = np.zeros(shape, dtype=np.bool_)
        self.src_round = np.ones(na, dtype=np.int64)  # per action: the source's `Neighbours.round_size`
        self._changed = np.zeros(n, dtype=np.int64)
        self._replan = np.zeros(n, dtype=np.bool_)
        self.guard = guard_of(cfg.transfer_guard) if source is not None else Guard()
        self.guard_log = GuardLog()
        if self._reach >= n or n * na * k * 16 <= DENSE_BYTES:
            self._allocate_all()
        if source is not None:
            for a in range(na):
                self._rebuild(a, np.arange(n, dtype=np.int64))

    def _allocate_all(self) -> None:
        """Every grid point's lists, rows and predecessor lists at once, block x for point x: where one
        instance reaches every point (no `min_weight`) or the grid is small, pools save nothing, and the
        grid's own order keeps neighbours close in memory for the planner."""
        n = self.grid.size
        for a in range(self.task.n_actions):
            self._reserve_lists(a, n)
        self.lst_slot[:], self.lst_used[:] = np.arange(n), n
        self._grow_rows(self.row_idx.shape[2], n)
        self.row_slot[:], self.row_used[0] = np.arange(n), n
        self.inf = grow_influence(self.inf, n)
        self.inf.slot[:], self.inf.used[0] = np.arange(n), n

    # --- learning ------------------------------------------------------------
    def add(
        self, state: np.ndarray, action: int, reward: float, next_state: np.ndarray, term: bool
    ) -> np.ndarray:
        """Add one instance; return the grid states whose rows changed for planning."""
        s = (state - self._low) / self._span
        delta = (next_state - self._low) / self._span - s
        inst = self.data[action].append(s, delta, reward, term)
        a, c = action, self.cfg
        self._reserve_lists(a, min(self._reach, self.grid.size - int(self.lst_used[a])))
        m = insert_instance(
            self.grid.states, s, inst, self.b2, c.min_fraction, c.min_weight, self._lists(a), self._changed
        )
        return self._rebuild(a, self._changed[:m].copy())

    def _lists(self, a: int) -> Lists:
        return Lists(
            self.lst_slot[a], self.lst_idx[a], self.lst_dist[a], self.cnt[a], self.wsum[a], self.reach2[a],
            self.lst_used[a : a + 1],
        )  # fmt: skip

    def _reserve_lists(self, a: int, free: int) -> None:
        """Make room in action a's list pool for `free` more grid points."""
        have, used = self.lst_idx[a].shape[0], int(self.lst_used[a])
        if have - used >= free:
            return
        grow = min(max(used + free, 2 * have), self.grid.size) - have
        self.lst_idx[a] = np.concatenate([self.lst_idx[a], np.zeros((grow, self.cfg.max_included), np.int64)])
        self.lst_dist[a] = np.concatenate([self.lst_dist[a], np.full((grow, self.cfg.max_included), np.inf)])

    def _rebuild(self, a: int, xs: np.ndarray) -> np.ndarray:
        if self.source is not None:
            self._fetch_source(a, xs)
        d, c, g, na = self.data[a], self.cfg, self.grid, self.task.n_actions
        self._replan[xs] = False
        farindex.remove(xs, a, na, self._rows(), *self._rev())
        own = InstanceArrays(d.state, d.delta, d.reward, d.term)
        src = InstanceArrays(self.src_state[a], self.src_delta[a], self.src_reward[a], self.src_term[a])
        params = RowParams(self.b2, c.threshold, c.max_source_instances, int(self.src_round[a]))
        stats = RowStats(self.pterm[a], self.rew[a], self.known[a], self.nsrc[a])
        while True:
            m = len(xs)
            dense = Stencil(
                np.zeros((m, g.width)), np.full((m, self._far), -1, np.int64), np.zeros((m, self._far))
            )
            if build_rows(xs, self._grid, self._lists(a), own, self.src_cnt[a], src, params, dense, stats,
                          self._replan) < 0:  # fmt: skip
                break
            self._far *= 2
        while (need := farindex.add(xs, a, na, dense.far_idx, dense.far_p, *self._rev())) > 0:
            grow = max(need, 2 * self.rev_code.shape[1]) - self.rev_code.shape[1]
            self.rev_code = np.pad(self.rev_code, ((0, 0), (0, grow)))
            self.rev_p = np.pad(self.rev_p, ((0, 0), (0, grow)))
        changed = xs[self._replan[xs]]
        update_influence(changed, a, self._rows(), self.inf, True)
        while (short := compact_rows(a, xs, dense, stats, g.neighbours, g.center, self._rows())) != (0, 0):
            self._grow_rows(*short)
        self._reserve_influence(int(self.row_n[changed, a].sum()))
        update_influence(changed, a, self._rows(), self.inf, False)
        prune_influence(self.inf)
        return changed

    def _reserve_influence(self, entries: int) -> None:
        """Make room for the predecessor lists of up to `entries` states not listed yet."""
        have, used = self.inf.p.shape[0], int(self.inf.used[0])
        free = min(entries, self.grid.size - used)
        if have - used < free:
            self.inf = grow_influence(self.inf, min(max(used + free, 2 * have), self.grid.size) - have)

    def _rows(self) -> CompactRows:
        if self._rows_cache is None or self._rows_cache.row_idx is not self.row_idx:  # rebuilt on growth
            self._rows_cache = CompactRows(
                self.row_slot, self.row_idx, self.row_p, self.row_off, self.row_used, self.row_n, self.pself,
                self.qrew, self.qknown,
            )  # fmt: skip
        return self._rows_cache

    def _grow_rows(self, width: int, blocks: int) -> None:
        """Widen the compact rows' pool to `width` entries (and an eighth: widths grow seldom, and every
        block pays for the width) and lengthen it to `blocks` (at least doubling)."""
        have_blocks, have_width = self.row_idx.shape[0], self.row_idx.shape[2]
        more = min(max(blocks, 2 * have_blocks), self.grid.size) - have_blocks if blocks > have_blocks else 0
        wider = width + width // 8 - have_width if width > have_width else 0
        pad = ((0, more), (0, 0), (0, wider))
        self.row_idx, self.row_p, self.row_off = (
            np.pad(r, pad) for r in (self.row_idx, self.row_p, self.row_off)
        )

    def _rev(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.rev_code, self.rev_p, self.rev_n

    def mdp(self) -> PlannerModel:
        """The arrays the planner reads (see `planner.py`)."""
        return PlannerModel(
            self.row_slot, self.row_idx, self.row_p, self.row_n, self.pself, self.qrew, self.qknown,
            self.inf.slot, self.inf.p, self.inf.x, self.inf.n, self.rev_code, self.rev_p, self.rev_n,
        )  # fmt: skip

    def _fetch_source(self, a: int, xs: np.ndarray) -> None:
        """Fetch (once) the source instances of rows whose own weight is short of the threshold."""
        assert self.source is not None
        need = xs[(self.src_cnt[a, xs] < 0) & (self.wsum[a, xs] < self.cfg.threshold)]
        if len(need) == 0 or self.cfg.max_source_instances == 0:
            self.src_cnt[a, need] = 0
            return
        at = self.task.unscale(self.grid.states[need])
        nb_ = self.source.neighbours(at, a, self.cfg.max_source_instances)
        self.guard_log.fetched += int(nb_.valid.sum())
        nb_ = self._guarded(at, nb_, count=True)
        k = nb_.valid.shape[1]
        states = self.task.scale(nb_.states)
        self.src_state[a, need, :k] = states
        self.src_delta[a, need, :k] = self.task.scale(nb_.next_states) - states
        self.src_reward[a, need, :k] = nb_.rewards
        self.src_term[a, need, :k] = nb_.terminated
        self.src_round[a] = nb_.round_size
        # Padded arrays: valid entries come first (in the source's order), so the count is the number valid.
        self.src_cnt[a, need] = nb_.valid.sum(axis=1)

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
        q = (state - self._low) / self._span
        out = np.empty(self.task.n_actions)
        c, g = self.cfg, self.grid
        params = (self.b2, c.min_fraction, c.min_weight, c.threshold, c.v_max)
        for a, d in enumerate(self.data):
            data = (d.state, d.delta, d.reward, d.term, d.index.arrays(), d.cells)
            value, short = _q_at(q, data, _NO_SOURCE, V, g.points, g.strides, params, (0, 1), c.max_included)
            if short and self.source is not None and c.max_source_instances > 0:
                # Own weight is short of the threshold: only now ask the source (the same answer as
                # asking first, without a k-d tree query per action and step once own data suffice).
                src = self._source_at(state, a)
                cap = (c.max_source_instances, int(self.src_round[a]))
                value = _q_at(q, data, src, V, g.points, g.strides, params, cap, c.max_included)[0]
            out[a] = value
        return out

    def _source_at(self, state: np.ndarray, a: int) -> tuple[np.ndarray, ...]:
        assert self.source is not None
        k = self.cfg.max_source_instances
        if k == 0:
            return _NO_SOURCE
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
                if inc > 0 and self.lst_slot[a, x] < 0:
                    self._reserve_lists(a, 1)
                    self.lst_slot[a, x] = self.lst_used[a]
                    self.lst_used[a] += 1
                if self.lst_slot[a, x] >= 0:
                    self.lst_idx[a][self.lst_slot[a, x]], self.lst_dist[a][self.lst_slot[a, x]] = idx, dist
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


_NO_SOURCE = (np.zeros((0, 1)), np.zeros((0, 1)), np.zeros(0), np.zeros(0, dtype=np.bool_))


@nb.njit(cache=True)
def _q_at(q, data, src, V, points, strides, params, cap, k_cap):
    """Q(s, a) at the scaled continuous state q from own instances (and source ones below threshold).

    data = (states, deltas, rewards, terminated, bucket index arrays, cells);
    params = (b^2, min_fraction, min_weight, threshold, V_max); cap = (at most this many source
    instances, added this many at a time). Returns (Q, whether the own instances alone weigh less
    than the threshold).
    """
    max_src, round_size = cap
    states, deltas, rewards, terms, index, cells = data
    b2, min_fraction, min_weight, threshold, v_max = params
    idx = np.zeros(k_cap, dtype=np.int64)
    dist = np.full(k_cap, np.inf)
    inc, total = bucket_nearest_first(q, states, index, cells, b2, min_fraction, min_weight, idx, dist)
    s_state, s_delta, s_reward, s_term = src
    short = total < threshold
    total, n_src = with_source(q, total, s_state, min(s_state.shape[0], max_src), b2, threshold, round_size)
    if total < threshold:
        return v_max, short
    y = np.empty(q.shape[0])
    value = 0.0
    for j in range(inc + n_src):
        own = j < inc
        i = idx[j] if own else j - inc
        p = (weight(dist[j], b2) if own else weight(np.sqrt(np.sum((s_state[i] - q) ** 2)), b2)) / total
        value += p * (rewards[i] if own else s_reward[i])
        if not (terms[i] if own else s_term[i]):
            y[:] = q + (deltas[i] if own else s_delta[i])
            value += p * interpolate(V, y, points, strides)
    return value, short
