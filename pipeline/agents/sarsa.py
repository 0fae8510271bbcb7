"""Sarsa(lambda) with CMAC tile coding: the paper's model-free baseline (Section 4.3, Figure 3).

Linear, epsilon-greedy Sarsa(lambda) over binary tile features (Sutton & Barto
1998, Figure 8.8) with replacing traces. Q(s, a) is the sum of one weight per
tiling; the weights start at 0, which is optimistic since every reward is -1.

Speed: the traces are sparse. Only traces above `min_trace` are kept, in an
active list (with lambda * gamma = 0.95 and `min_trace` = 0.01, a trace lives
90 steps, so at most 14 * 92 entries), and the update runs over that list in a
numba-compiled kernel. Random numbers come from the agent's own
`np.random.default_rng(seed)` in Python, never from numba's generator.

>>> from pipeline.tasks import get_spec
>>> agent = SarsaAgent(get_spec("mc2d-standard"), seed=0)
>>> agent.act(np.array([-0.5, 0.0])) in (0, 1, 2)
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numba
import numpy as np

from pipeline.agents.base import check_memory, register_agent, typed_options
from pipeline.agents.tiles import TileCoder, tile_indices
from pipeline.core.agent import Frozen, Transition
from pipeline.core.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec


@dataclass(frozen=True)
class SarsaConfig:
    """Sarsa(lambda)/CMAC parameters; the defaults are the paper's (Section 4.3)."""

    alpha: float = 0.5
    """Step size, split over the tilings: each active tile's weight moves by alpha / n_tilings."""
    epsilon: float = 0.1
    """Initial probability of a uniformly random action."""
    epsilon_decay: float = 0.999
    """Factor applied to epsilon after every episode (the paper's 0.1% decay)."""
    lam: float = 0.95
    """Trace decay lambda."""
    gamma: float = 1.0
    """Discount factor (the tasks are undiscounted)."""
    n_tilings: int = 14
    """Number of CMAC tilings over all scaled state variables (the paper: 14)."""
    tiles_per_dim: int = 8
    """Intervals per state variable in one tiling (the paper does not print it; 8 as in Sutton's 2D CMAC)."""
    min_trace: float = 0.01
    """Traces that decay below this are dropped, to keep the active set small (0 keeps every trace)."""
    clear_other_actions: bool = True
    """Replacing traces also zero the other actions' traces of the visited tiles (Singh & Sutton 1996)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"SarsaConfig.{f.name} must be a finite number, got {value}")
        if self.n_tilings < 1 or self.tiles_per_dim < 1:
            raise ValueError(
                f"SarsaConfig.n_tilings and tiles_per_dim must be >= 1, got {self.n_tilings}, "
                f"{self.tiles_per_dim}"
            )
        if not 0.0 < self.epsilon_decay <= 1.0 or not 0.0 <= self.min_trace < 1.0:
            raise ValueError(
                f"SarsaConfig.epsilon_decay must be in (0, 1] and min_trace in [0, 1), got "
                f"{self.epsilon_decay}, {self.min_trace}"
            )
        if self.alpha <= 0.0:
            raise ValueError(f"SarsaConfig.alpha must be > 0, got {self.alpha}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"SarsaConfig.epsilon must be in [0, 1], got {self.epsilon}")
        if not 0.0 <= self.lam <= 1.0 or not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"SarsaConfig.lam and gamma must be in [0, 1], got {self.lam}, {self.gamma}")

    @classmethod
    def from_options(cls, options: Mapping[str, Any] | None) -> SarsaConfig:
        """A config from option names, or a `ValueError` naming the unknown ones."""
        options = dict(options or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(
                f"agent 'sarsa' has no option {', '.join(unknown)}; "
                f"its options are {', '.join(sorted(known))}"
            )
        return cls(**typed_options(cls(), options, "sarsa"))


@numba.njit(cache=True)
def q_values(theta: np.ndarray, size: int, feats: np.ndarray, out: np.ndarray) -> int:
    """out[a] = sum of the weights of action a at the active tiles `feats`; returns the greedy action.

    Ties go to the lowest action index.
    """
    best = 0
    for a in range(out.shape[0]):
        total = 0.0
        base = a * size
        for f in feats:
            total += theta[base + f]
        out[a] = total
        if total > out[best]:
            best = a
    return best


@numba.njit(cache=True)
def features_and_q(
    state: np.ndarray,
    low: np.ndarray,
    span: np.ndarray,
    offsets: np.ndarray,
    tiles_per_dim: int,
    theta: np.ndarray,
    size: int,
    feats: np.ndarray,
    q: np.ndarray,
) -> int:
    """Tiles of the raw `state` into `feats`, Q(state, .) into `q`; returns the greedy action."""
    scaled = (state - low) / span
    tile_indices(scaled, offsets, tiles_per_dim, feats)
    return q_values(theta, size, feats, q)


@numba.njit(cache=True)
def sarsa_update(
    theta: np.ndarray,
    trace: np.ndarray,
    in_list: np.ndarray,
    active: np.ndarray,
    n_active: int,
    size: int,
    feats: np.ndarray,
    action: int,
    target: float,
    step: float,
    decay: float,
    min_trace: float,
    clear_others: bool,
) -> int:
    """One Sarsa(lambda) step with replacing traces over the active list; returns its new length.

    Decays every trace by `decay` (gamma * lambda) and drops those below
    `min_trace`, replaces the traces of (s, a), then moves every traced weight
    by `step * (target - Q(s, a)) * trace`.
    """
    kept = 0
    for j in range(n_active):
        i = active[j]
        value = trace[i] * decay
        if value > 0.0 and value >= min_trace:
            trace[i] = value
            active[kept] = i
            kept += 1
        else:
            trace[i] = 0.0
            in_list[i] = False
    n_active = kept
    n_actions = theta.shape[0] // size
    if clear_others:
        for b in range(n_actions):
            if b != action:
                for f in feats:
                    trace[b * size + f] = 0.0
    q = 0.0
    for f in feats:
        i = action * size + f
        q += theta[i]
        trace[i] = 1.0
        if not in_list[i]:
            in_list[i] = True
            active[n_active] = i
            n_active += 1
    gain = step * (target - q)
    for j in range(n_active):
        i = active[j]
        theta[i] += gain * trace[i]
    return n_active


@numba.njit(cache=True)
def clear_traces(trace: np.ndarray, in_list: np.ndarray, active: np.ndarray, n_active: int) -> None:
    for j in range(n_active):
        trace[active[j]] = 0.0
        in_list[active[j]] = False


def trace_capacity(cfg: SarsaConfig, n_features: int) -> int:
    """An upper bound on the active list's length: traces live `log(min_trace) / log(decay)` steps."""
    decay = cfg.gamma * cfg.lam
    if cfg.min_trace <= 0.0 or decay >= 1.0:
        return n_features
    lifetime = 0 if decay <= 0.0 else math.ceil(math.log(cfg.min_trace) / math.log(decay))
    return min(n_features, cfg.n_tilings * (lifetime + 2))


class SarsaAgent:
    """Epsilon-greedy Sarsa(lambda) on CMAC features of the scaled state.

    The runner calls act(s), then observe(s, a, r, s'); observe already picks
    a' at s' (Sarsa needs it for its target) and the next act(s') returns it.
    A truncated episode (the step limit) bootstraps from Q(s', a'); a
    terminated one (the goal) does not.
    """

    name = "sarsa"

    def __init__(self, task: TaskSpec, seed: int, cfg: SarsaConfig | None = None) -> None:
        self.task = task
        self.seed = seed
        self.cfg = cfg or SarsaConfig()
        self.rng = np.random.default_rng(seed)
        self.coder = TileCoder(task.n_dims, self.cfg.n_tilings, self.cfg.tiles_per_dim)
        self.epsilon = self.cfg.epsilon
        n_features = task.n_actions * self.coder.size
        check_memory(
            n_features * 17,  # theta, trace (float64) and in_list (bool) per feature
            f"Sarsa with {self.cfg.n_tilings} tilings of {self.cfg.tiles_per_dim} tiles per variable",
            "use a smaller --set tiles_per_dim or n_tilings",
        )
        self.theta = np.zeros(n_features, dtype=np.float64)
        self.trace = np.zeros(n_features, dtype=np.float64)
        self.in_list = np.zeros(n_features, dtype=np.bool_)
        self.active = np.zeros(trace_capacity(self.cfg, n_features), dtype=np.int64)
        self.n_active = 0
        self._step = self.cfg.alpha / self.cfg.n_tilings
        self._q = np.zeros(task.n_actions, dtype=np.float64)
        self._low, self._span = task.low, task.high - task.low
        # The (state, tiles, action) chosen last, by act() or by observe() for s'.
        self._state: np.ndarray | None = None
        self._feats = np.zeros(self.cfg.n_tilings, dtype=np.int64)
        self._next_feats = np.zeros(self.cfg.n_tilings, dtype=np.int64)
        self._greedy_feats = np.zeros(self.cfg.n_tilings, dtype=np.int64)  # scratch of `greedy`
        self._action = 0

    # --- the policy ---------------------------------------------------------
    def _choose(self, state: np.ndarray, feats: np.ndarray) -> int:
        """Epsilon-greedy at `state`; writes its tiles into `feats` and Q into `self._q`."""
        explore = self.rng.random() < self.epsilon
        greedy = self._tiles(state, feats)
        return int(self.rng.integers(self.task.n_actions)) if explore else greedy

    def _tiles(self, state: np.ndarray, feats: np.ndarray) -> int:
        return int(
            features_and_q(
                state, self._low, self._span, self.coder.offsets, self.cfg.tiles_per_dim,
                self.theta, self.coder.size, feats, self._q,
            )
        )  # fmt: skip

    def _is_current(self, state: np.ndarray) -> bool:
        # The runner hands back the very array observe() saw as s'; compare values otherwise.
        return self._state is not None and (state is self._state or np.array_equal(state, self._state))

    def act(self, state: np.ndarray) -> int:
        if not self._is_current(state):
            self._state = np.asarray(state, dtype=np.float64)
            self._action = self._choose(self._state, self._feats)
        return self._action

    def greedy(self, state: np.ndarray) -> int:
        """argmax_a Q(s, a) (epsilon 0, ties to the lowest index); no random number is drawn."""
        return self._tiles(np.asarray(state, dtype=np.float64), self._greedy_feats)

    def freeze(self) -> Frozen:
        """The greedy policy with learning off: epsilon 0, no weight or trace updates, no epsilon decay."""
        return Frozen(self, self.greedy)

    # --- learning -----------------------------------------------------------
    def observe(self, transition: Transition) -> None:
        if not self._is_current(transition.state):  # not the state act() saw: its tiles, no random draw
            self._tiles(np.asarray(transition.state, dtype=np.float64), self._feats)
        target = transition.reward
        next_feats = self._next_feats
        next_action = 0
        if not transition.terminated:
            next_state = np.asarray(transition.next_state, dtype=np.float64)
            next_action = self._choose(next_state, next_feats)
            target += self.cfg.gamma * float(self._q[next_action])
        self.n_active = sarsa_update(
            self.theta,
            self.trace,
            self.in_list,
            self.active,
            self.n_active,
            self.coder.size,
            self._feats,
            int(transition.action),
            float(target),
            self._step,
            self.cfg.gamma * self.cfg.lam,
            self.cfg.min_trace,
            self.cfg.clear_other_actions,
        )
        if transition.terminated or transition.truncated:
            self._state = None
            return
        self._state = transition.next_state
        self._feats, self._next_feats = next_feats, self._feats
        self._action = next_action

    def end_episode(self) -> dict[str, float]:
        clear_traces(self.trace, self.in_list, self.active, self.n_active)
        self.n_active = 0
        self._state = None
        used = self.epsilon
        self.epsilon *= self.cfg.epsilon_decay
        return {"epsilon": used}

    def q(self, state: np.ndarray) -> np.ndarray:
        """Q(state, a) for every action (a copy)."""
        self._tiles(np.asarray(state, dtype=np.float64), np.empty_like(self._feats))
        return self._q.copy()

    def params(self) -> dict[str, Any]:
        return {"seed": self.seed, **asdict(self.cfg)}


@register_agent("sarsa")
def _sarsa(
    task: TaskSpec, seed: int, options: Mapping[str, Any] | None = None, source: InstanceSource | None = None
) -> SarsaAgent:
    if source is not None:
        raise ValueError("agent 'sarsa' cannot use source instances (only fitted-rmax can)")
    return SarsaAgent(task, seed, SarsaConfig.from_options(options))
