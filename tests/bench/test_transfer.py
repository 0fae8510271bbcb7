"""`timbrel bench transfer`: runs end to end (tiny); its source generator and recorder hook are real."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import numpy as np
import pytest

from pipeline.agents.base import AGENTS
from pipeline.bench import transfer as bench_transfer
from pipeline.bench.table import BenchRow, format_table
from pipeline.bench.transfer import record, synthetic_source
from pipeline.core.agent import Transition
from pipeline.core.instances import InstanceSource
from pipeline.tasks import TaskSpec, get_spec
from pipeline.transfer import SourceIndex, find_mapping
from tests.conftest import timbrel


def test_bench_transfer_quick_runs() -> None:
    out = timbrel("bench", "transfer", "--quick", timeout=120)
    assert out.returncode == 0, out.stderr
    assert "index ready, 10,000 tuples" in out.stdout
    assert "states/s" in out.stdout


def test_synthetic_source_follows_the_task() -> None:
    source = synthetic_source(5000, 50, seed=3)
    task = source.task
    assert source.n == 5000
    assert np.all(source.state >= task.low) and np.all(source.state <= task.high)
    assert np.all(source.next_state[source.terminated, 0] >= 0.5)
    assert not np.any(source.next_state[~source.terminated, 0] >= 0.5)
    assert set(np.unique(source.action)) == {0, 1, 2}


def test_recorded_run_serves_as_a_source() -> None:
    source = record("mc2d-standard", "random", episodes=1, seed=0)
    assert source.n == 500  # a random car does not reach the goal in one episode
    mc3d = get_spec("mc3d")
    index = SourceIndex(find_mapping(source.task, mc3d), source)
    got = index.neighbours(np.array([[-0.5, 0.0, -0.5, 0.0]]), mc3d.action_index("north"), 20)
    assert got.valid.all()
    held = np.array([-0.5, 0.0])
    for state, next_state in zip(got.states[0], got.next_states[0], strict=True):
        halves = [(state[:2], next_state[:2]), (state[2:], next_state[2:])]
        # One alternative's variables came from the source; the other's are x_T's in both states.
        assert any(np.array_equal(s, held) and np.array_equal(n, held) for s, n in halves)


class AsksTheSource:
    """Stand-in for Fitted R-MAX: bang-bang on x, and asks its source at every step."""

    name = "fitted-rmax"
    ended: ClassVar[list[bool]] = []
    """Whether each episode that ended, in order, had a source (shared by all instances)."""
    plans: ClassVar[bool] = False
    """Report "backups": one per step, two with a source."""

    def __init__(self, task: TaskSpec, source: InstanceSource | None) -> None:
        self.task, self.source, self.asked, self.seen = task, source, 0, 0

    def act(self, state: np.ndarray) -> int:
        if self.source is not None:
            got = self.source.neighbours(state[None, :], self.task.n_actions - 1, 20)
            self.asked += int(got.valid.sum())
        return self.task.n_actions - 1 if state[1] >= 0 else 0

    def observe(self, transition: Transition) -> None:
        self.seen += 1

    def end_episode(self) -> dict[str, float]:
        self.ended.append(self.source is not None)
        plans = {"backups": float(self.seen * (2 if self.source else 1))} if self.plans else {}
        self.seen = 0
        return {"asked": float(self.asked), **plans}

    def params(self) -> dict[str, Any]:
        return {}


@pytest.mark.filterwarnings("ignore::pipeline.transfer.NoSourceDataWarning")
def test_per_step_hook_runs_with_a_registered_learner(monkeypatch: pytest.MonkeyPatch) -> None:
    made: list[AsksTheSource] = []

    def factory(task, seed, options=None, source=None):
        made.append(AsksTheSource(task, source))
        return made[-1]

    monkeypatch.setitem(AGENTS, bench_transfer.FITTED_RMAX, factory)
    rows = bench_transfer.per_step_rows(replace(bench_transfer.QUICK, per_step=True), seed=0)
    assert [r.unit for r in rows] == ["ms/step", "ms/step"] and rows[0].ours > 0 and rows[0].baseline > 0
    assert "relevance guard" in rows[1].what and rows[1].baseline == rows[0].ours  # against the first run
    # source recording, then mc3d with the index, without, and with the index and the relevance guard
    assert [m.source is not None for m in made] == [False, True, False, True]
    assert made[1].asked > 0
    # A longer trial adds its whole-run row, from the same two runs, run episode by episode in turn.
    made.clear()
    sizes = replace(bench_transfer.QUICK, per_step=True, target_episodes=1, trial_episodes=3, seeds=2)
    monkeypatch.setattr(AsksTheSource, "ended", [])
    rows = bench_transfer.per_step_rows(sizes, seed=0)
    # per seed: its 1-episode source recording, then the three runs of 3 episodes in turn
    assert AsksTheSource.ended == ([False] + [True, False, True] * 3) * 2
    assert [r.what for r in rows] == [
        "mc3d transfer, first 1 episodes",
        "mc3d transfer, relevance guard, first 1 episodes",
        "mc3d transfer, 3-episode trials",
    ]
    assert [m.source is not None for m in made] == [False, True, False, True] * 2  # each seed its own source
    assert all(r.ours > 0 and r.baseline > 0 for r in rows)
    assert all(r.spread is not None and r.spread.total > 0 for r in rows) and "2 seeds" in rows[2].note
    # A learner that reports its planner's backups gets their row, per step, beside the first row.
    monkeypatch.setattr(AsksTheSource, "plans", True)
    rows = bench_transfer.per_step_rows(replace(bench_transfer.QUICK, per_step=True), seed=0)
    assert [r.unit for r in rows] == ["ms/step", "ms/step", "backups/step"]
    assert rows[2].ours == 2.0 and rows[2].baseline == 1.0  # the same steps: the policy ignores the source
    assert "CPU per backup" in rows[2].note


def test_table_says_n_a_where_a_ratio_is_undefined() -> None:
    rows = [
        BenchRow("transfer", "index memory", 0.0, 0.0, "MB", higher_is_better=False),
        BenchRow("transfer", "index ready", 1.0, 2.0, "s", higher_is_better=False),
    ]
    memory, ready = format_table(rows).splitlines()[2:4]
    assert "n/a" in memory and "nan" not in memory
    assert "2.00x" in ready
