"""Fitted R-MAX (Jong & Stone 2007; Algorithm 1 of Taylor, Jong & Stone 2008), registered as `fitted-rmax`.

After every observed transition the instance joins D^a, the rows of the
(x, a) it reaches are rebuilt (`model.py`) and the values are re-planned
warm from the changed states until the Bellman residual is <= 0.01
(`planner.py`). The action is greedy on Q computed at the actual continuous
state, ties to the lowest action index. With a source, the negative-transfer
guard (`guard.py`, `FittedRMaxConfig.transfer_guard`) may drop translated
instances, switch the source off, or (its `tie` part) break ties at the value
floor with `np.random.default_rng(seed)`, the only random numbers it draws.
`freeze()` is the greedy policy on the current model with learning off (`timbrel evaluate`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pipeline.agents.base import register_agent
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig, resolve_config
from pipeline.agents.fitted_rmax.guard import Moment, at_floor
from pipeline.agents.fitted_rmax.jumps import plan_with_jumps
from pipeline.agents.fitted_rmax.model import FittedModel
from pipeline.agents.fitted_rmax.planner import bellman_residual, exact_sums, value_iteration
from pipeline.agents.fitted_rmax.value_grid import ValueGrid, value_grid
from pipeline.core.agent import Frozen, Transition
from pipeline.core.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec

NEVER = 2.0**62
"""More backups than any planning call makes: `jump_sweeps = inf` (never jump) as a whole number."""


class FittedRMaxAgent:
    """Model-based, optimistic, greedy: the learner on both sides of TIMBREL."""

    name = "fitted-rmax"

    def __init__(
        self,
        task: TaskSpec,
        cfg: FittedRMaxConfig | None = None,
        source: InstanceSource | None = None,
        seed: int = 0,
        preset: str = "paper",
    ) -> None:
        self.task, self.seed, self.preset = task, seed, preset
        self.cfg = cfg or FittedRMaxConfig()
        self.model = FittedModel(task, self.cfg, source)
        self.bounds = self.model.bounds  # gamma, V_max and the floor (`config.planning_bounds`)
        self.V = np.full(self.model.grid.size, self.bounds.v_max)
        self.C = np.zeros((self.model.grid.size, task.n_actions))  # warm sums, see planner.py
        self._dirty: list[np.ndarray] = []  # states whose rows changed since the last plan, each sorted
        self._converged = False  # the last planning call converged: the next scans its seeds only
        self._steps = 0
        self._episodes = self._episode_steps = 0  # where the guard acted (GuardLog.off_at)
        self.rng = np.random.default_rng(seed)  # the guard's `tie` only
        self._episode = {"backups": 0.0, "planning_calls": 0.0, "capped": 0.0, "jumps": 0.0}
        # Source instances per row at the start of the episode running / just ended (for value_snapshot).
        self._src_start = self._src_episode = self.model.row_stats.nsrc.copy()
        if source is not None:  # rows filled from source data before any own instance
            self._dirty.append(np.flatnonzero(self.model.row_stats.known.any(axis=0)))
            self.plan()

    # --- Agent protocol -------------------------------------------------------
    def act(self, state: np.ndarray) -> int:
        """argmax_a Q(s, a) at the actual state (first index on ties; the guard may intervene)."""
        q = self.model.evaluate(state, self.V)
        best = int(q.argmax())
        guard, c = self.model.guard, self.bounds
        if not guard.active or not at_floor(float(q[best]), c.v_max, c.floor):
            return best
        if guard.floor and self.model.source is not None and (self.model.row_stats.nsrc > 0).any():
            self._switch_off_source()
            q = self.model.evaluate(state, self.V)
        ties = np.flatnonzero(q == q.max())
        if guard.tie and len(ties) > 1 and at_floor(float(q.max()), c.v_max, c.floor):
            self.model.guard_log.ties += 1
            return int(self.rng.choice(ties))
        return int(ties[0])

    def greedy(self, state: np.ndarray) -> int:
        """argmax_a Q(s, a) at the actual state on the current model and values, ties to the lowest
        index; it changes nothing (the guard does not act, no random number is drawn)."""
        return int(self.model.evaluate(state, self.V).argmax())

    def freeze(self) -> Frozen:
        """The greedy policy with learning off: no instance joins the model, nothing is re-planned."""
        return Frozen(self, self.greedy)

    def _switch_off_source(self) -> None:
        """The guard's `floor`: own data alone from now on, values re-planned from V_max."""
        m = self.model
        m.switch_off_source()
        m.guard_log.off_at = Moment(self._episodes, self._episode_steps)
        self._replan_everywhere()

    def take_source(self, source: InstanceSource) -> None:
        """TIMBREL from now on, for an agent built without a source (`learn --mapping auto` gives it the
        source once it has searched the mapping): every row rebuilt with the source instances where own
        weight is short, values re-planned from V_max as a fresh agent with a source plans them."""
        self.model.take_source(source)
        self._src_start = self.model.row_stats.nsrc.copy()
        self._replan_everywhere()

    def _replan_everywhere(self) -> None:
        """Every row changed: values re-planned from V_max, the warm sums recomputed everywhere."""
        m, c = self.model, self.bounds
        self.V[:] = c.v_max
        everywhere = np.arange(m.grid.size, dtype=np.int64)
        exact_sums(everywhere, self.V, self.C, m.mdp())
        self._dirty.append(everywhere)
        self._converged = False
        self.plan()

    def observe(self, transition: Transition) -> None:
        t = transition
        changed = self.model.add(t.state, t.action, t.reward, t.next_state, t.terminated)
        self._dirty.append(changed)
        self._steps += 1
        self._episode_steps += 1
        if self._steps % self.cfg.plan_every == 0 or t.terminated or t.truncated:
            self.plan()

    def end_episode(self) -> dict[str, float]:
        stats = {**self._episode, **self.model.stats()}
        if self.model.guard.active:
            stats.update(self.model.guard_log.stats())
        self._episode = dict.fromkeys(self._episode, 0.0)
        self._episodes += 1
        self._episode_steps = 0
        self._src_episode, self._src_start = self._src_start, self.model.row_stats.nsrc.copy()
        return stats

    def params(self) -> dict[str, Any]:
        return {"preset": self.preset, "seed": self.seed, **self.cfg.to_dict()}

    def guard_note(self) -> str | None:
        """One line on what the transfer guard did to transfer, and why (None: nothing)."""
        if not self.model.guard.active:
            return None
        self.model.note_relevance()
        return self.model.guard_log.note(self.task)

    def value_snapshot(self) -> ValueGrid:
        """Q, known and source flags over the grid as of the last planning call (drawn by `replay`).

        Q(x, a) = C[x, a] + p_self V(x) is the planner's own value of the row (V_max where
        unknown). The source instances reported are those the rows held at the start of the
        last episode that ended (or of the one running, before any ended): own data only
        ever displace them, so that is every one used in the episode.
        """
        rows = self.model.rows
        q = np.where(rows.qknown, self.C + rows.pself * self.V[:, None], self.bounds.v_max)
        return value_grid(self.model, q, self._src_episode)

    # --- planning -------------------------------------------------------------
    def plan(self) -> int:
        """Re-plan from the changed states until every Bellman residual is <= cfg.residual."""
        seeds = self._seeds()
        m, c, b = self.model, self.cfg, self.bounds
        planned = plan_with_jumps(
            self.V, self.C, seeds, m.mdp(), b.v_max, b.floor,
            c.residual, c.max_backups, int(min(c.jump_sweeps * m.grid.size * self.task.n_actions, NEVER)),
            not self._converged,
        )  # fmt: skip
        self._converged = planned.backups < c.max_backups
        self._episode["backups"] += planned.backups
        self._episode["planning_calls"] += 1
        self._episode["capped"] += float(planned.backups >= c.max_backups)
        self._episode["jumps"] += planned.jumps
        return planned.backups

    def _seeds(self) -> np.ndarray:
        """The states changed since the last planning call, sorted (each entry of `_dirty` is)."""
        dirty, self._dirty = self._dirty, []
        if len(dirty) == 1:
            return dirty[0]
        return np.unique(np.concatenate(dirty)).astype(np.int64) if dirty else np.zeros(0, dtype=np.int64)

    def residual(self) -> float:
        """The current Bellman residual of V on the model (for tests and checks)."""
        m, b = self.model, self.bounds
        return float(bellman_residual(self.V, m.mdp(), b.v_max, b.floor))

    def plan_naive(self, max_sweeps: int = 100_000) -> int:
        """The naive learner's step: rebuild every row, full value iteration from the current V.

        Returns the state-action backups it did (sweeps x states x actions).
        """
        m, c = self.model, self.cfg
        m.rebuild_from_scratch()
        self._converged = False  # V and C change everywhere: the next call scans all states
        sweeps = value_iteration(
            self.V, m.mdp(), self.bounds.v_max, self.bounds.floor, c.residual, max_sweeps
        )
        exact_sums(np.arange(m.grid.size), self.V, self.C, m.mdp())  # V changed everywhere
        return int(sweeps * m.grid.size * self.task.n_actions)

    def plan_from_scratch(self, theta: float | None = None, max_sweeps: int = 100_000) -> np.ndarray:
        """Naive reference: rebuild every row and run full value iteration from V = V_max."""
        m, c = self.model, self.cfg
        m.rebuild_from_scratch()
        self._converged = False
        V = np.full(m.grid.size, self.bounds.v_max)
        value_iteration(
            V,
            m.mdp(),
            self.bounds.v_max,
            self.bounds.floor,
            c.residual if theta is None else theta,
            max_sweeps,
        )
        return V


@register_agent("fitted-rmax")
def make_fitted_rmax(
    task: TaskSpec, seed: int, options: Mapping[str, Any] | None = None, source: InstanceSource | None = None
) -> FittedRMaxAgent:
    """Factory: options are `FittedRMaxConfig` field names and `preset` (see `config.PRESETS`)."""
    cfg, preset = resolve_config(task, options)
    return FittedRMaxAgent(task, cfg, source, seed=seed, preset=preset)
