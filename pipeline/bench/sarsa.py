"""The Sarsa rows of `timbrel bench agent`: us per step of Sarsa(lambda)/CMAC vs a naive NumPy version.

The baseline is the same algorithm written the obvious way: tiles computed
with NumPy, a dense trace vector over every weight, decayed and applied in
full at every step (Sutton & Barto 1998, Figure 8.8, without the sparse
active list or the compiled kernels). Both agents run on the same task with
the same seed; only their act + observe calls are timed (the task's step is
not), after a warm-up that compiles the numba kernels.
"""

from __future__ import annotations

import time

import numpy as np

import pipeline
from pipeline.agents.sarsa import SarsaAgent, SarsaConfig
from pipeline.agents.tiles import TileCoder
from pipeline.bench.table import BenchConfig, BenchRow
from pipeline.core.agent import Agent, Transition
from pipeline.tasks.spec import TaskSpec


class NaiveSarsa:
    """Dense-trace NumPy Sarsa(lambda)/CMAC: the baseline of the benchmark, not for use."""

    name = "naive-sarsa"

    def __init__(self, task: TaskSpec, seed: int, cfg: SarsaConfig | None = None) -> None:
        self.cfg = cfg or SarsaConfig()
        self.task = task
        self.rng = np.random.default_rng(seed)
        self.coder = TileCoder(task.n_dims, self.cfg.n_tilings, self.cfg.tiles_per_dim)
        self.theta = np.zeros((task.n_actions, self.coder.size))
        self.trace = np.zeros_like(self.theta)
        self.epsilon = self.cfg.epsilon
        self._strides = (self.cfg.tiles_per_dim + 1) ** np.arange(task.n_dims)
        self._base = np.arange(self.cfg.n_tilings) * self.coder.tiles_per_tiling
        self._next: int | None = None

    def _tiles(self, state: np.ndarray) -> np.ndarray:
        scaled = np.clip(self.task.scale(state), 0.0, 1.0)
        n = self.cfg.tiles_per_dim
        coords = np.minimum(np.floor(scaled * n + self.coder.offsets), n)
        return self._base + coords.astype(np.int64) @ self._strides

    def _choose(self, feats: np.ndarray) -> int:
        explore = self.rng.random() < self.epsilon
        q = self.theta[:, feats].sum(axis=1)
        return int(self.rng.integers(self.task.n_actions)) if explore else int(np.argmax(q))

    def act(self, state: np.ndarray) -> int:
        if self._next is None:
            self._next = self._choose(self._tiles(state))
        return self._next

    def observe(self, t: Transition) -> None:
        feats = self._tiles(t.state)
        self.trace *= self.cfg.gamma * self.cfg.lam
        self.trace[:, feats] = 0.0
        self.trace[t.action, feats] = 1.0
        delta = t.reward - self.theta[t.action, feats].sum()
        self._next = None
        if not t.terminated:
            next_feats = self._tiles(t.next_state)
            self._next = self._choose(next_feats)
            delta += self.cfg.gamma * self.theta[self._next, next_feats].sum()
        self.theta += (self.cfg.alpha / self.cfg.n_tilings) * delta * self.trace
        if t.terminated or t.truncated:
            self._next = None

    def end_episode(self) -> dict[str, float]:
        self.trace[:] = 0.0
        self.epsilon *= self.cfg.epsilon_decay
        return {}

    def params(self) -> dict[str, object]:
        return {}


def _us_per_step(agent: Agent, task_id: str, seed: int, steps: int) -> float:
    """Mean wall time of act + observe over `steps` steps of the task, in microseconds."""
    env = pipeline.tasks.make(task_id, seed=seed)
    state, _ = env.reset()
    spent, done = 0.0, 0
    while done < steps:
        start = time.perf_counter()
        action = agent.act(state)
        middle = time.perf_counter()
        next_state, reward, terminated, truncated, _ = env.step(action)
        resume = time.perf_counter()
        agent.observe(Transition(state, action, float(reward), next_state, terminated, truncated))
        spent += (middle - start) + (time.perf_counter() - resume)
        done += 1
        state = next_state
        if terminated or truncated:
            agent.end_episode()
            state, _ = env.reset()
    return spent / steps * 1e6


def sarsa_rows(cfg: BenchConfig) -> list[BenchRow]:
    rows = []
    for task_id in ("mc3d", "mc2d-standard"):
        spec = pipeline.tasks.get_spec(task_id)
        ours_steps, naive_steps = (600, 200) if cfg.quick else (20_000, 2_000)
        _us_per_step(SarsaAgent(spec, cfg.seed), task_id, cfg.seed, 50)  # compile the kernels
        ours = _us_per_step(SarsaAgent(spec, cfg.seed), task_id, cfg.seed, ours_steps)
        naive = _us_per_step(NaiveSarsa(spec, cfg.seed), task_id, cfg.seed, naive_steps)
        rows.append(
            BenchRow(
                bench="agent",
                what=f"sarsa act+observe {task_id}",
                ours=ours,
                baseline=naive,
                unit="us/step",
                baseline_name="dense-trace NumPy Sarsa(lambda)",
                higher_is_better=False,
                note=f"{SarsaAgent(spec, 0).theta.size:,} weights",
            )
        )
    return rows
