"""The Sarsa benchmark runs, and its naive baseline is the same algorithm as the fast agent."""

from __future__ import annotations

import numpy as np
import pytest

import pipeline
from pipeline.agents.sarsa import SarsaAgent, SarsaConfig
from pipeline.bench.sarsa import NaiveSarsa, sarsa_rows
from pipeline.bench.table import BenchConfig, load_benches
from pipeline.core.loop import run_trial


def test_fast_agent_matches_the_dense_textbook_update() -> None:
    spec = pipeline.tasks.get_spec("mc2d-standard")
    cfg = SarsaConfig(min_trace=0.0)  # keep every trace, as the dense version does
    fast, naive = SarsaAgent(spec, 5, cfg), NaiveSarsa(spec, 5, cfg)
    steps = []
    for agent in (fast, naive):
        env = pipeline.tasks.make(spec.id, seed=5)
        steps.append([r.steps for r in run_trial(env, agent, 2, seed=5)])
    assert steps[0] == steps[1]
    assert np.allclose(fast.theta.reshape(naive.theta.shape), naive.theta, atol=1e-9)
    assert np.abs(naive.theta).max() > 0.1


def test_bench_sarsa_quick_rows() -> None:
    rows = sarsa_rows(BenchConfig(quick=True))
    assert {r.what for r in rows} == {"sarsa act+observe mc3d", "sarsa act+observe mc2d-standard"}
    assert all(r.ours > 0 and r.baseline > 0 and r.unit == "us/step" for r in rows)


def test_bench_agent_ends_with_the_sarsa_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.bench import agent

    monkeypatch.setattr(agent, "CASES", agent.CASES[1:2])  # mc2d-standard mc2d: the cheapest case
    monkeypatch.setattr(agent, "PAIRS", (("mc2d-standard", "gym-mountaincar"),))  # acrobot takes minutes
    rows = load_benches()["agent"](BenchConfig(quick=True))
    assert [r.what for r in rows[-2:]] == ["sarsa act+observe mc3d", "sarsa act+observe mc2d-standard"]
    assert any(r.what.startswith("act query") for r in rows)  # and the Fitted R-MAX rows before them
    pair = [r for r in rows if r.what.startswith("gym-mountaincar from mc2d-standard")]
    assert [r.what.split()[-1] for r in pair] == ["median", "mean"] and all(r.ours > 0 for r in pair)
