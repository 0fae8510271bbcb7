"""Relevance: how well each source's translated instances agree with the target's own, per region.

The guard's `relevance` part (`guard.py`). After Lazaric, Restelli &
Bonarini (ICML 2008, sample relevance) and the mapping search's scoring
(`pipeline/transfer/search.py`), on-line: every instance the target observes,
(s, a, r, s', done), is predicted from each source's translated instances
of action a nearest to s, weighed as the averager weighs them
(`exp(-(d / b)^2)` in scaled units), as the relative effect the model would
use (the weighted mean change `s'_i - s_i`, reward and termination). Its
error is the absolute difference from what the target did, per part: each
variable's change and the reward (in units of the target's reward range).
The null error is that of predicting nothing (no change). Both are summed
per source, action and **region** (a coarse grid of `cells` per variable
over the scaled state), a region's sums shrunk toward the action's over all
regions with `prior` instances' worth of weight, and a part's score is

    explained = 1 - (E_region + prior E_action / n_action) / (N_region + prior N_action / n_action)

(the reward's against an error of the whole range). The termination is
compared and kept (1 where the predicted chance of an end is on the wrong
side of 1/2) but does not count: measured, it only ever dropped right
sources (mc2d-standard into itself: the weighed neighbours blur the goal's
edge, 7 wrong-side steps against 6 episode ends, -17%), while a source that
never ends scores 0 there, not below (it predicts what predicting nothing
predicts), and one that predicts ends the target does not see is
optimistic, which visits correct. Sources that never end are the explore
rule's (below). The source's score is that of the part it explains
worst: a source right about y and reversed in x is wrong. 1 is a source
that predicts the target exactly there, 0 one no better than predicting
nothing, below 0 one that is worse (a source whose actions have the
opposite effect scores about -1). Once an action has `n_min` own
instances, a source is **dropped** from a region where explained < 0
(taken back where it rises above `readmit`), and several sources are ranked
per region by explained (in steps of `step`; ties go to a source whose data
hold an episode's end, then to the order given).

**Explore** (the guard's drive-to-explore rule): a source whose data hold no
instance that ended an episode, for a target whose success is to end one,
cannot show the way to success; all it can do is take R-MAX's optimism away
from the (x, a) it fills. Such a source fills a row (x, a) only once the
target's own data confirm it there: an own instance of action a whose
nearest grid point is x (and the region's explained >= 0). Every (x, a) the
target has not tried stays optimistic, as without transfer; where it has,
the source tops its own data up. (Confirming a whole region at once was
tried first: the region around the goal is confirmed before the goal is
found, and the source then takes the optimism away there; docs/guard.md.)

Nothing here knows a task: it reads the target's `TaskSpec` (ranges, reward
range, success rule), the sources' answers and the target's own instances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.core.source_set import SourceSet, ends_episodes
from pipeline.tasks.spec import TaskSpec

MAX_REGIONS = 4096
"""At most this many regions (cells per variable ** variables)."""


@dataclass(frozen=True)
class RelevanceConfig:
    """How relevance is measured and used."""

    cells: int = 4
    """Regions per variable (fewer where the task has many variables: at most `MAX_REGIONS` in all)."""
    prior: float = 5.0
    """A region's estimate counts the action's over all regions as this many instances."""
    n_min: int = 10
    """Own instances of an action before a source can be dropped for it."""
    readmit: float = 0.2
    """A dropped source comes back where explained rises above this."""
    step: float = 0.25
    """Several sources are ranked by explained in steps of this."""
    saturate: int = 64
    """A region's evidence stops growing once every source has this many instances of the action there."""
    explore: bool = True
    """Hold back sources that hold no episode's end until the target's own data confirm them."""


class RelevantSources:
    """An `InstanceSource` over one or several sources that leaves out, per region and action, the
    sources the target's own data contradict (and, with `explore`, those not yet confirmed)."""

    def __init__(
        self,
        sources: InstanceSource | SourceSet,
        task: TaskSpec,
        breadth: float,
        k: int,
        config: RelevanceConfig,
        points: tuple[int, ...] | None = None,
    ) -> None:
        self.set = sources if isinstance(sources, SourceSet) else SourceSet([sources])
        self.task, self.cfg, self.k = task, config, max(int(k), 1)
        self.b2 = breadth * breadth
        d, na, ns = task.n_dims, task.n_actions, len(self.set)
        self.cells = max(2, min(config.cells, math.floor(MAX_REGIONS ** (1.0 / d) + 1e-9)))
        self.n_regions = self.cells**d
        self._low, self._span = task.low, task.high - task.low
        low, high = task.reward_range
        self._r_span = high - low if math.isfinite(high - low) and high > low else 1.0
        self.shows_end = np.array([ends_episodes(s) for s in self.set.members])
        """Per source: its data hold an instance that ended an episode."""
        held = config.explore and task.success == "terminated"
        self.held_back = held & ~self.shows_end
        """Per source: held back until confirmed (`explore`)."""
        shape = (ns, na, self.n_regions)
        self.n = np.zeros(shape)
        self.err = np.zeros((*shape, d + 2))  # per variable, reward, termination (absolute, unscaled)
        self.null = np.zeros((*shape, d + 2))
        self.own_n = np.zeros((na, self.n_regions))
        self.points = np.asarray(points if points is not None else (self.cells + 1,) * d, dtype=np.int64)
        """Grid values per variable of the learner's grid (confirmation by nearest grid point)."""
        self._strides = np.r_[np.cumprod(self.points[::-1])[::-1][1:], 1].astype(np.int64)
        self.tried = np.zeros((na, int(np.prod(self.points))), dtype=np.bool_)
        """(a, x): the target has an own instance of a whose nearest grid point is x."""
        grid = np.stack(np.meshgrid(*[np.linspace(0, 1, p) for p in self.points], indexing="ij"), -1)
        self.point_region = self.regions_of_scaled(grid.reshape(-1, d))
        """The region of each grid point."""
        self.dropped = np.zeros(shape, dtype=np.bool_)
        self.usable = ~self.held_back[:, None, None] & np.ones(shape, dtype=np.bool_)
        self.rank = np.zeros(shape)
        self.observed = 0
        """Own instances compared with the sources."""
        for a in range(na):  # before any own data: the prior's use and order
            self._update(a)

    # --- regions -------------------------------------------------------------
    def regions_of_scaled(self, u: np.ndarray) -> np.ndarray:
        """Region of each scaled state (rows of `u` in [0, 1])."""
        c = np.clip(np.floor(np.asarray(u) * self.cells), 0, self.cells - 1).astype(np.int64)
        return c @ (self.cells ** np.arange(c.shape[-1])[::-1])

    def nearest_points(self, u: np.ndarray) -> np.ndarray:
        """The learner's nearest grid point of each scaled state."""
        idx = np.clip(np.rint(np.asarray(u) * (self.points - 1)), 0, self.points - 1).astype(np.int64)
        return idx @ self._strides

    def regions(self, xs: np.ndarray) -> np.ndarray:
        """Region of each raw target state."""
        return self.regions_of_scaled((np.asarray(xs, dtype=np.float64) - self._low) / self._span)

    # --- InstanceSource ------------------------------------------------------
    def neighbours(self, xs: np.ndarray, action: int, k: int) -> Neighbours:
        xs = np.asarray(xs, dtype=np.float64)
        u = (xs - self._low) / self._span
        r = self.regions_of_scaled(u)
        use = self.usable[:, action, r]
        if self.held_back.any():
            tried = self.tried[action, self.nearest_points(u)]
            use = use & (~self.held_back[:, None] | tried[None, :])
        prio = np.where(use, self.rank[:, action, r], np.inf).T
        return self.set.ranked(xs, action, k, prio)

    @property
    def round_size(self) -> int:
        return int(getattr(self.set.members[0], "round_size", 1)) if len(self.set) == 1 else 1

    # --- learning --------------------------------------------------------------
    def observe(self, s: np.ndarray, a: int, r: float, s2: np.ndarray, done: bool) -> np.ndarray:
        """Compare one own instance with every source's prediction; return the grid points whose rows
        of action `a` may now use other source instances (use, or order, changed)."""
        u = (np.asarray(s, dtype=np.float64) - self._low) / self._span
        change = (np.asarray(s2, dtype=np.float64) - self._low) / self._span - u
        reg = int(self.regions_of_scaled(u[None, :])[0])
        self.own_n[a, reg] += 1
        x = int(self.nearest_points(u[None, :])[0])
        fresh = np.zeros(0, dtype=np.int64)
        if self.held_back.any() and not self.tried[a, x]:
            self.tried[a, x] = True
            fresh = np.array([x], dtype=np.int64)
        if self.n[:, a, reg].min() >= self.cfg.saturate:
            return self._points(a, fresh)
        self.observed += 1
        null = np.concatenate([np.abs(change), [0.0, float(done)]])
        for j, src in enumerate(self.set.members):
            nb = src.neighbours(np.asarray(s, dtype=np.float64)[None, :], a, self.k)
            valid = nb.valid[0]
            if not valid.any():
                continue
            st = (nb.states[0][valid] - self._low) / self._span
            dl = (nb.next_states[0][valid] - self._low) / self._span - st
            w = np.exp(-((st - u) ** 2).sum(axis=1) / self.b2)
            total = w.sum()
            if not total > 0.0:
                continue  # no source instance near enough to fill a row here
            w /= total
            pred = np.concatenate(
                [w @ dl, [w @ nb.rewards[0][valid], w @ nb.terminated[0][valid].astype(np.float64)]]
            )
            miss = np.abs(pred - np.concatenate([change, [r, float(done)]]))
            miss[-2] /= self._r_span
            miss[-1] = float(miss[-1] > 0.5)  # on the wrong side: the averager blurs ends near a goal
            self.n[j, a, reg] += 1
            self.err[j, a, reg] += miss
            self.null[j, a, reg] += null
        return self._points(a, fresh)

    def _points(self, a: int, fresh: np.ndarray) -> np.ndarray:
        """Grid points of the regions whose sources changed for action a, and `fresh` ones."""
        regions = self._update(a)
        if len(regions) == 0:
            return fresh
        return np.union1d(np.flatnonzero(np.isin(self.point_region, regions)), fresh)

    def explained(self, a: int) -> np.ndarray:
        """(n_sources, n_regions) explained share of the null error, shrunk toward the action's."""
        n = self.n[:, a]
        n_all = np.maximum(n.sum(axis=1), 1.0)[:, None, None]
        e = self.err[:, a] + self.cfg.prior * self.err[:, a].sum(axis=1, keepdims=True) / n_all
        z = self.null[:, a] + self.cfg.prior * self.null[:, a].sum(axis=1, keepdims=True) / n_all
        return _worst_part(e, z, n + self.cfg.prior * (n.sum(axis=1, keepdims=True) > 0))

    def _update(self, a: int) -> np.ndarray:
        """Re-decide action a's sources in every region; the regions where anything changed."""
        c = self.cfg
        ex = self.explained(a)
        judged = (self.n[:, a].sum(axis=1) >= c.n_min)[:, None]
        was = self.dropped[:, a]
        dropped = judged & np.where(was, ex <= c.readmit, ex < 0.0)
        usable = ~dropped & (~self.held_back[:, None] | (ex >= 0.0))
        rank = np.zeros_like(ex)
        if len(self.set) > 1:
            level = -np.floor(np.clip(ex, -1.0, 1.0) / c.step)
            key = level * 4 + np.where(self.shows_end, 0, 2)[:, None]
            rank = np.argsort(np.argsort(key, axis=0, kind="stable"), axis=0, kind="stable").astype(
                np.float64
            )
        changed = ((usable != self.usable[:, a]) | (usable & (rank != self.rank[:, a]))).any(axis=0)
        self.dropped[:, a], self.usable[:, a], self.rank[:, a] = dropped, usable, rank
        return np.flatnonzero(changed)

    # --- reporting ---------------------------------------------------------------
    def summary(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per source: (action, region) pairs dropped, (x, a) held back not yet tried by the target
        (`explore`), and explained over all own instances (NaN before any comparison)."""
        ns = len(self.set)
        dropped = self.dropped.reshape(ns, -1).sum(axis=1)
        waiting = np.where(self.held_back, (~self.tried).sum(), 0)
        n = self.n.reshape(ns, -1).sum(axis=1)
        e, z = (t.reshape(ns, -1, t.shape[-1]).sum(axis=1) for t in (self.err, self.null))
        overall = np.where(n > 0, _worst_part(e, z, n), np.nan)
        return dropped, waiting, overall


def _worst_part(err: np.ndarray, null: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The explained share of the part a source explains worst, from summed errors (..., d + 2): each
    variable's change (against predicting no change; a variable that did not change is left out) and
    the reward (against an error of the whole reward range); 0 where nothing was compared. The
    termination's errors are kept (`err[..., -1]`) but do not count: see the module's docstring."""
    d = err.shape[-1] - 2
    moved = null[..., :d] > 1e-9 * np.maximum(n, 1.0)[..., None]
    parts = np.where(moved, 1.0 - err[..., :d] / np.where(moved, null[..., :d], 1.0), np.inf)
    reward = 1.0 - err[..., d] / np.maximum(n, 1.0)
    worst = np.minimum(parts.min(axis=-1), reward)
    return np.where(n > 0, worst, 0.0)
