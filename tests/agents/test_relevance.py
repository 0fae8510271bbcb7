"""The relevance guard: a source whose actions have the opposite effect is left out, a right one kept, the
right one of two comes first, a source without an episode's end waits for the target's own data, and
several sources merge as `SourceSet` says. The task is made up here: a point on the unit square pushed
along x by its two actions while y drifts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.agents.fitted_rmax.relevance import RelevanceConfig, RelevantSources
from pipeline.commands.learn import LearnConfig
from pipeline.core.agent import Transition
from pipeline.core.instances import Neighbours
from pipeline.tasks.spec import Action, TaskSpec, Variable
from pipeline.transfer import SourceSet

TASK = TaskSpec(
    id="push",
    gym_id="none",
    variables=(Variable("x", 0.0, 1.0), Variable("y", 0.0, 1.0)),
    actions=(Action("back"), Action("forth")),
    max_episode_steps=50,
    reward_range=(-1.0, -1.0),
    goal=(("x", 0.95),),
)
STEP, DRIFT = 0.08, 0.03


def step(s: np.ndarray, a: np.ndarray, reverse: bool = False) -> np.ndarray:
    """The push: `forth` adds STEP to x (`back` takes it off; the other way round if `reverse`)."""
    sign = np.where(np.asarray(a) == 1, 1.0, -1.0) * (-1.0 if reverse else 1.0)
    out = np.array(s, dtype=np.float64)
    out[..., 0] = np.clip(out[..., 0] + sign * STEP, 0.0, 1.0)
    out[..., 1] = np.clip(out[..., 1] + DRIFT, 0.0, 1.0)
    return out


class Instances:
    """What `ends_episodes` reads of a source: its recorded flags."""

    def __init__(self, terminated: np.ndarray) -> None:
        self.terminated, self.origin = terminated, ""


class Source:
    """Translated instances already in the target's coordinates, the nearest first (brute force)."""

    def __init__(self, reverse: bool = False, ends: bool = True, n: int = 600, seed: int = 3) -> None:
        rng = np.random.default_rng(seed)
        self.s = rng.uniform(0, 1, (n, 2))
        self.a = rng.integers(0, 2, n)
        self.s2 = step(self.s, self.a, reverse)
        self.done = (self.s2[:, 0] >= 0.95) & ends
        self.instances = Instances(self.done)
        self.round_size = 1

    def neighbours(self, xs: np.ndarray, action: int, k: int) -> Neighbours:
        rows = np.flatnonzero(self.a == action)
        d = ((xs[:, None, :] - self.s[rows][None, :, :]) ** 2).sum(axis=2)
        pick = rows[np.argsort(d, axis=1, kind="stable")[:, :k]]
        return Neighbours(
            self.s[pick], self.s2[pick], -np.ones(pick.shape), self.done[pick], np.ones(pick.shape, bool)
        )


def own(n: int = 60, seed: int = 0) -> list[tuple[np.ndarray, int, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s, a = rng.uniform(0, 0.85, 2), int(rng.integers(0, 2))
        out.append((s, a, step(s, np.array(a))))
    return out


def judge(sources: Source | SourceSet, n: int = 60) -> RelevantSources:
    rel = RelevantSources(sources, TASK, breadth=0.2, k=10, config=RelevanceConfig(explore=False))
    for s, a, s2 in own(n):
        rel.observe(s, a, -1.0, s2, bool(s2[0] >= 0.95))
    return rel


def test_a_source_whose_actions_are_reversed_is_left_out_and_a_right_one_kept() -> None:
    wrong, right = judge(Source(reverse=True)), judge(Source())
    _, _, explained = wrong.summary()
    assert explained[0] < 0  # worse than predicting no change at all
    assert wrong.dropped.all() and not wrong.usable.any()  # every action, every region
    xs = np.array([[0.3, 0.3], [0.7, 0.6]])
    assert not wrong.neighbours(xs, 1, 5).valid.any()
    assert right.summary()[2][0] > 0.5 and not right.dropped.any()
    assert right.neighbours(xs, 1, 5).valid.all()


def test_of_two_sources_the_right_one_comes_first() -> None:
    rel = judge(SourceSet([Source(reverse=True), Source(seed=4)], ["wrong", "right"]))
    _, _, explained = rel.summary()
    assert explained[0] < 0 < explained[1]
    nb = rel.neighbours(np.array([[0.4, 0.2]]), 1, 6)
    moved = (nb.next_states - nb.states)[0, nb.valid[0], 0]
    assert len(moved) == 6 and np.all(moved > 0)  # all `forth` pushes of the right source
    # Before any own data the two interleave, first of each, then second of each.
    fresh = SourceSet([Source(reverse=True), Source(seed=4)]).neighbours(np.array([[0.4, 0.2]]), 1, 4)
    assert np.sign((fresh.next_states - fresh.states)[0, :, 0]).tolist() == [-1, 1, -1, 1]


def test_one_source_in_a_set_answers_as_it_does_alone() -> None:
    src, xs = Source(), np.random.default_rng(5).uniform(0, 1, (7, 2))
    alone, inset = src.neighbours(xs, 0, 5), SourceSet([src]).neighbours(xs, 0, 5)
    for name in ("states", "next_states", "rewards", "terminated", "valid"):
        assert np.array_equal(getattr(alone, name), getattr(inset, name))


def agent(source: Source, guard: str = "relevance") -> FittedRMaxAgent:
    cfg = FittedRMaxConfig(grid_points=5, breadth=0.2, threshold=2.0, transfer_guard=guard)
    return FittedRMaxAgent(TASK, cfg, source, seed=0)


def feed(ag: FittedRMaxAgent, n: int = 40) -> None:
    for s, a, s2 in own(n):
        ag.observe(Transition(s, a, -1.0, s2, bool(s2[0] >= 0.95), False))


def test_the_learner_drops_a_reversed_sources_rows_and_plans_on() -> None:
    wrong = agent(Source(reverse=True))
    assert wrong.model.row_stats.nsrc.sum() > 0  # trusted until the target's own data say otherwise
    feed(wrong)
    assert wrong.model.row_stats.nsrc.sum() == 0
    assert wrong.residual() <= wrong.cfg.residual  # the rows it rebuilt were planned again
    stats = wrong.end_episode()
    assert stats["guard_regions_dropped"] > 0 and stats["guard_relevance"] < 0
    note = wrong.guard_note()
    assert note is not None and "contradict" in note
    right = agent(Source())
    feed(right)
    assert right.model.row_stats.nsrc.sum() > 0 and right.end_episode()["guard_regions_dropped"] == 0
    assert right.guard_note() is None


def test_a_source_without_an_episodes_end_waits_for_the_targets_own_data() -> None:
    ag = agent(Source(ends=False))
    assert ag.model.row_stats.nsrc.sum() == 0 and not ag.model.row_stats.known.any()  # all optimistic
    s = np.array([0.5, 0.5])
    ag.observe(Transition(s, 1, -1.0, step(s, np.array(1)), False, False))
    x = int(ag.model.relevance.nearest_points(s[None, :])[0])  # type: ignore[union-attr]
    assert ag.model.row_stats.nsrc[1, x] > 0  # tried: the source tops own data up there
    assert ag.model.row_stats.nsrc[0].sum() == 0  # the other action is still untried everywhere
    assert ag.end_episode()["guard_held"] == 2 * 25 - 1
    # The floor rule alone (`on`) lets it fill every row at once, as the paper's TIMBREL does.
    assert agent(Source(ends=False), "on").model.row_stats.nsrc.sum() > 0


def test_learn_takes_several_sources_but_one_mapping_only_with_one() -> None:
    a, b, out = Path("a"), Path("b"), Path("o")
    cfg = LearnConfig(task="mc3d", source=[a, b], out=out)
    assert cfg.source == [a, b]
    assert LearnConfig(task="mc3d", source=[a], out=out).source == a
    with pytest.raises(ValueError, match="--mapping is for one --source"):
        LearnConfig(task="mc3d", source=[a, b], mapping=Path("m.toml"), out=out)
    with pytest.raises(ValueError, match="minari"):
        LearnConfig(task="mc3d", source=[Path("minari:x"), b], out=out)
