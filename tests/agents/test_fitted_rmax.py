"""Fitted R-MAX end to end on real tasks, with tiny budgets."""

from __future__ import annotations

import itertools
import pickle
from dataclasses import replace

import numpy as np
import pytest

from pipeline import tasks
from pipeline.agents import AGENTS, make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.config import PRESETS, FittedRMaxConfig, resolve_config
from pipeline.agents.fitted_rmax.model import FittedModel
from pipeline.core.loop import run_trial

MC2D = tasks.get_spec("mc2d-standard")


def _agent(task: str = "mc2d-standard", **options: object) -> FittedRMaxAgent:
    agent = make_agent("fitted-rmax", tasks.get_spec(task), 0, options)
    assert isinstance(agent, FittedRMaxAgent)
    return agent


def test_registered_with_the_papers_defaults() -> None:
    assert "fitted-rmax" in AGENTS
    cfg = FittedRMaxConfig()
    assert (cfg.grid_points, cfg.breadth) == (9, 0.4)
    assert (cfg.min_fraction, cfg.threshold, cfg.v_max) == (0.1, 1.0, 0.0)
    mc3d, preset = resolve_config(tasks.get_spec("mc3d"))
    assert preset == "paper" and mc3d == replace(cfg, points=(("x", 8), ("y", 8)))
    assert mc3d.grid(tasks.get_spec("mc3d")) == (8, 9, 8, 9)
    original, _ = resolve_config(MC2D, {"preset": "original"})
    assert original.breadth == 1 / 16 and original.grid(MC2D) == (17, 17)
    assert original.min_weight == 0.01 and original.min_fraction == 0.01
    assert set(PRESETS) >= {"paper", "mc2d", "original"}


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"breadth": -0.1}, "breadth"),
        ({"grid_points": 0}, "empty"),
        ({"points.x_dot": 1}, "grid"),
        ({"points.z": 4}, "no variable 'z'"),
        ({"points.x": "many"}, "points.x='many': expected a whole number"),
        ({"preset": "nope"}, "unknown Fitted R-MAX preset"),
        ({"bredth": 0.3}, "unknown Fitted R-MAX option bredth"),
        ({"breadth": "wide"}, "breadth=.wide.: expected a number"),
        ({"min_fraction": 1.5}, "min_fraction"),
    ],
)
def test_bad_config_is_a_clear_error(options: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_agent("fitted-rmax", MC2D, 0, options)


def test_unknown_task_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown task 'mc4d'"):
        tasks.get_spec("mc4d")


def _steps(agent: FittedRMaxAgent, episodes: int, seed: int = 0, task: str = "mc2d-standard") -> list[int]:
    return [r.steps for r in run_trial(tasks.make(task, seed=seed), agent, episodes, seed)]


def test_a_seeded_run_is_deterministic() -> None:
    a, b = _agent(), _agent()
    assert _steps(a, 3, seed=5) == _steps(b, 3, seed=5)
    assert np.array_equal(a.V, b.V)


def test_a_pickled_agent_learns_on_exactly_as_the_original() -> None:
    """A checkpoint continues the run: the model pickles its tables, not the views the compiled calls
    take of them (`FittedModel.plain()`), which a pickle would copy."""
    agent = _agent(preset="original")
    _steps(agent, 1, seed=4)
    copy = pickle.loads(pickle.dumps(agent))
    assert _steps(agent, 2, seed=6) == _steps(copy, 2, seed=6)
    assert np.array_equal(agent.V, copy.V) and np.array_equal(agent.C, copy.C)
    for name in ("cnt", "wsum", "lst_slot"):
        assert np.array_equal(getattr(agent.model, name), getattr(copy.model, name)), name


def _packed_influence(m: FittedModel) -> tuple[np.ndarray, ...]:
    """The predecessor lists (p, x, o, n, pos by state) built straight from the rows: a dense
    rinfl[y, o, a] = P(y | x, a) for the stencil predecessor x of y at offset o, packed by offset."""
    n, width, na = m.grid.size, m.grid.width, m.task.n_actions
    rinfl = np.zeros((n, width, na))
    rows = m.rows
    for x in range(n):
        for a in range(na):
            s = rows.row_start[x, a]
            for j in range(s, s + rows.row_n[x, a]):
                if rows.row_off[j] >= 0:
                    rinfl[rows.row_idx[j], rows.row_off[j], a] = rows.row_p[j]
    p, pred, o = np.zeros((n, width, na)), np.zeros((n, width), np.int32), np.zeros((n, width), np.int32)
    count, pos = np.zeros(n, np.int64), np.full((n, width), -1, np.int16)
    for y in range(n):
        offsets = np.flatnonzero(rinfl[y].max(axis=1))
        k = len(offsets)
        p[y, :k], o[y, :k], count[y] = rinfl[y, offsets], offsets, k
        pred[y, :k] = m.grid.neighbours[y, width - 1 - offsets]
        pos[y, offsets] = np.arange(k)
    return p, pred, o, count, pos


@pytest.mark.parametrize("task", ["mc2d-standard", "mc3d"])
def test_the_predecessor_lists_match_the_rows_after_many_row_changes(task: str) -> None:
    agent = _agent(task)
    _steps(agent, 2 if task == "mc3d" else 4, seed=3, task=task)
    m = agent.model
    want_p, want_x, want_o, want_n, want_pos = _packed_influence(m)
    assert np.array_equal(m.inf.n, want_n) and want_n.max() > 1
    listed = m.inf.slot >= 0
    assert not want_n[~listed].any()  # lists only where needed
    assert m.inf.cap[listed].sum() <= m.inf.used[0] <= m.inf.x.shape[0]
    assert np.array_equal(m.inf.pos, want_pos)
    for y in np.flatnonzero(listed):
        b, k = m.inf.slot[y], want_n[y]
        assert k <= m.inf.cap[y]
        assert np.array_equal(m.inf.o[b : b + k], want_o[y, :k]), y
        assert np.array_equal(m.inf.x[b : b + k], want_x[y, :k]), y
        assert np.array_equal(m.inf.p[b : b + k], want_p[y, :k]), y
    extents = sorted((m.inf.slot[y], m.inf.slot[y] + m.inf.cap[y]) for y in np.flatnonzero(listed))
    assert all(b0 >= a1 for (_, a1), (b0, _) in itertools.pairwise(extents))  # no two overlap


@pytest.mark.parametrize("task", ["mc2d-standard", "mc3d"])
def test_planning_from_the_seeds_alone_after_a_converged_call_changes_nothing(task: str) -> None:
    seeds_only, full = _agent(task), _agent(task)
    scans = []

    def plan_scanning_all() -> int:
        full._converged = False
        return FittedRMaxAgent.plan(full)

    def plan_counting() -> int:
        scans.append(not seeds_only._converged)
        return FittedRMaxAgent.plan(seeds_only)

    full.plan, seeds_only.plan = plan_scanning_all, plan_counting  # type: ignore[method-assign]
    episodes = 1 if task == "mc3d" else 3
    assert _steps(seeds_only, episodes, seed=4, task=task) == _steps(full, episodes, seed=4, task=task)
    assert np.array_equal(seeds_only.V, full.V) and np.array_equal(seeds_only.C, full.C)
    assert scans[0] and not any(scans[1:])  # only the first call scanned every state
    assert seeds_only.residual() <= seeds_only.cfg.residual + 1e-12


def test_short_mc2d_run_reaches_the_goal() -> None:
    results = list(run_trial(tasks.make("mc2d-standard", seed=0), _agent(), 6, 0))
    assert any(r.success for r in results)
    assert 0 < results[-1].stats["known_fraction"] <= 1
    assert sum(r.stats["backups"] for r in results) > 0


def test_incremental_model_and_planning_equal_the_naive_rebuild() -> None:
    agent = _agent(residual=1e-7)
    _steps(agent, 2, seed=1)
    assert agent.residual() <= 1e-7
    m = agent.model
    rows = ("row_start", "row_idx", "row_p", "row_off", "row_n", "pself", "qrew", "qknown")

    def tables() -> dict[str, np.ndarray]:
        r, st = m.rows, m.row_stats
        return {
            **{k: getattr(r, k) for k in rows}, "pterm": st.pterm, "rew": st.rew, "known": st.known,
            "cnt": m.cnt, "wsum": m.wsum, "lst_slot": m.lst_slot,
        }  # fmt: skip

    before = {k: v.copy() for k, v in tables().items()}
    V_incremental = agent.V.copy()
    V_scratch = agent.plan_from_scratch(theta=1e-9)
    after = tables()
    for name, value in before.items():
        assert np.array_equal(after[name], value), name
    assert np.allclose(V_incremental, V_scratch, atol=1e-3)


def test_the_residual_stays_within_budget_after_every_step() -> None:
    agent = _agent()
    env = tasks.make("mc2d-standard", seed=2)
    state, _ = env.reset(seed=2)
    for _ in range(60):
        action = agent.act(state)
        nxt, reward, term, trunc, _ = env.step(action)
        from pipeline.core.agent import Transition

        agent.observe(Transition(state, action, float(reward), nxt, bool(term), bool(trunc)))
        assert agent.residual() <= agent.cfg.residual + 1e-12
        state = nxt


def test_acting_is_greedy_at_the_continuous_state_with_ties_to_the_lowest_index() -> None:
    agent = _agent()
    state = np.array([-0.5, 0.0])
    assert agent.act(state) == 0  # nothing known: every action is worth V_max, the first wins
    q = agent.model.evaluate(state, agent.V)
    assert np.all(q == agent.cfg.v_max)
