"""Source instances are kept once each (`source_pool.py`), and the rows read the values they were given."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.agents.fitted_rmax import source_pool
from pipeline.agents.fitted_rmax.source_pool import SourcePool, distinct_rows
from tests.agents.test_source import SPEC, _agent
from tests.agents.test_source import StubSource as ShiftedSource


def _rows_with_repeats(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    distinct = rng.normal(size=(40, 6))
    distinct[5, 2] = -0.0  # -0.0 and 0.0 are different bits: kept apart, never merged wrongly
    distinct[6] = distinct[5]
    distinct[6, 2] = 0.0
    return distinct[rng.integers(0, 40, size=500)]


def _check(rows: np.ndarray) -> None:
    first, inverse = distinct_rows(rows)
    assert np.array_equal(rows[first][inverse].view(np.uint64), rows.view(np.uint64))
    unique_bits = np.unique(rows.view(np.uint64), axis=0)
    assert len(first) == len(unique_bits)  # each distinct row once


def test_distinct_rows_are_exact() -> None:
    _check(_rows_with_repeats(0))


def test_distinct_rows_stay_exact_when_hashes_collide(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(source_pool, "_MIX", np.uint64(0))  # the hash is then the last column alone
    rows = _rows_with_repeats(1)
    rows[:, -1] = 1.0  # every row has the same hash
    first, inverse = distinct_rows(rows)
    assert np.array_equal(rows[first][inverse], rows)
    assert len(first) > 1


def test_the_pool_returns_where_each_instance_went() -> None:
    pool = SourcePool(2)
    rng = np.random.default_rng(2)
    batches = []
    for _ in range(3):  # grows past its first capacity
        state, delta = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
        state[25:], delta[25:] = state[:25], delta[:25]
        reward, term = rng.normal(size=50), rng.random(50) < 0.3
        reward[25:], term[25:] = reward[:25], term[:25]
        batches.append((pool.add(state, delta, reward, term), state, delta, reward, term))
    assert pool.n == 75  # each batch's 25 repeated instances stored once
    again = pool.add(*batches[1][1:])
    assert pool.n == 75 and np.array_equal(again, batches[1][0])  # found again, not stored twice
    for idx, state, delta, reward, term in batches:
        assert idx.dtype == np.int32
        assert np.array_equal(pool.state[idx], state) and np.array_equal(pool.delta[idx], delta)
        assert np.array_equal(pool.reward[idx], reward) and np.array_equal(pool.term[idx], term)


def test_the_pool_finds_stored_instances_exactly_when_hashes_collide(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(source_pool, "_MIX", np.uint64(0))  # the hash is then the last column alone
    pool, rng = SourcePool(1), np.random.default_rng(3)
    term = np.zeros(30, dtype=np.bool_)  # the last column: every instance has the same hash
    first = pool.add(rng.normal(size=(30, 1)), rng.normal(size=(30, 1)), rng.normal(size=30), term)
    state, delta, reward = rng.normal(size=(30, 1)), rng.normal(size=(30, 1)), rng.normal(size=30)
    state[:10], delta[:10], reward[:10] = (
        pool.state[first[:10]],
        pool.delta[first[:10]],
        pool.reward[first[:10]],
    )
    second = pool.add(state, delta, reward, term)
    assert np.array_equal(pool.state[second], state) and np.array_equal(pool.reward[second], reward)
    assert pool.n <= 60


def test_rows_index_the_instances_the_source_gave() -> None:
    """Every grid point gets the same instances (relative to itself); the pool holds each once."""
    source = ShiftedSource(w=0.3)
    model = _agent(source).model
    for a in range(SPEC.n_actions):
        at = model.task.unscale(model.grid.states)
        nb_ = source.neighbours(at, a, model.cfg.max_source_instances)
        states = model.task.scale(nb_.states)
        got = model.src_pool.state[model.fetched.idx[a, :, : states.shape[1]]]
        assert np.array_equal(got, states)
        delta = model.src_pool.delta[model.fetched.idx[a, :, : states.shape[1]]]
        assert np.array_equal(delta, model.task.scale(nb_.next_states) - states)
    assert model.src_pool.n <= SPEC.n_actions * model.grid.size * model.cfg.max_source_instances
