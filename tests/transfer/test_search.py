"""Mapping search: it finds a known mapping on synthetic data, ranks a wrong action below the right one,
writes a file the loader and the index take, and is deterministic with a seed."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pipeline.tasks import get_spec
from pipeline.tasks.spec import Action, TaskSpec, Variable
from pipeline.transfer.index import SourceIndex
from pipeline.transfer.mapping import format_mapping, parse_mapping
from pipeline.transfer.search import SearchConfig, candidate_alternatives, joint_search, search_mappings
from pipeline.transfer.source import SourceInstances

# A made-up task: a cart whose push changes its speed (by -1, 0, +1 times 0.05), whose speed moves its
# position, and whose far right end is a goal. The "target" is the same task with its variables in the
# other order and its actions renamed and reordered; a third variable of the target never changes.
POS, VEL = Variable("pos", 0.0, 1.0), Variable("vel", -1.0, 1.0)


def _task(tid: str, variables: tuple[Variable, ...], actions: tuple[str, ...]) -> TaskSpec:
    return TaskSpec(
        id=tid,
        gym_id=f"test/{tid}",
        variables=variables,
        actions=tuple(Action(a) for a in actions),
        max_episode_steps=100,
        reward_range=(-1.0, -1.0),
    )


SOURCE = _task("cart", (POS, VEL), ("back", "stay", "push"))
TARGET = _task(
    "cart-renamed",
    (Variable("speed", -1.0, 1.0), Variable("where", 0.0, 1.0), Variable("colour", 0.0, 1.0)),
    ("forward", "reverse", "idle"),
)
PUSH = {"back": -1.0, "stay": 0.0, "push": 1.0}
TARGET_PUSH = {"forward": 1.0, "reverse": -1.0, "idle": 0.0}
RIGHT = {"forward": "push", "reverse": "back", "idle": "stay"}


def _step(pos: np.ndarray, vel: np.ndarray, push: np.ndarray, rng: np.random.Generator) -> tuple:
    vel2 = np.clip(vel + 0.05 * push + rng.normal(0, 0.002, len(vel)), -1, 1)
    pos2 = np.clip(pos + 0.05 * vel2, 0, 1)
    return pos2, vel2, pos2 >= 0.98


def source_instances(n: int, seed: int) -> SourceInstances:
    rng = np.random.default_rng(seed)
    pos, vel = rng.uniform(0, 1, n), rng.uniform(-1, 1, n)
    action = rng.integers(0, 3, n)
    push = np.array([PUSH[SOURCE.action_names[a]] for a in action])
    pos2, vel2, done = _step(pos, vel, push, rng)
    return SourceInstances(
        SOURCE, np.c_[pos, vel], action, -np.ones(n), np.c_[pos2, vel2], done, origin="made-up source"
    )


def target_instances(n: int, seed: int) -> SourceInstances:
    rng = np.random.default_rng(seed)
    pos, vel, colour = rng.uniform(0, 1, n), rng.uniform(-1, 1, n), rng.uniform(0, 1, n)
    action = rng.integers(0, 3, n)
    push = np.array([TARGET_PUSH[TARGET.action_names[a]] for a in action])
    pos2, vel2, done = _step(pos, vel, push, rng)
    return SourceInstances(
        TARGET,
        np.c_[vel, pos, colour],
        action,
        -np.ones(n),
        np.c_[vel2, pos2, colour],
        done,
        origin="made-up target",
    )


def test_candidates_pair_variables_of_the_same_range_only() -> None:
    found = candidate_alternatives(SOURCE, TARGET)
    # speed <- vel or held, where <- pos or held, colour <- pos or held (one of them at most): 3*3... less
    # the empty one and those using pos twice.
    assert (("speed", "vel"), ("where", "pos")) in found
    assert all(len({s for _, s in alt}) == len(alt) for alt in found)
    assert len(found) == 2 * 3 - 1  # speed in {vel, -}, (where, colour) in {(pos,-), (-,pos), (-,-)}


def test_the_search_finds_the_reordered_variables_and_renamed_actions() -> None:
    result = search_mappings(source_instances(3000, 0), target_instances(300, 1))
    best = result.ranked[0]
    assert dict(best.pairs) == {"speed": "vel", "where": "pos"}
    assert dict(best.actions) == RIGHT
    assert result.kept == (best,)
    assert result.scored == len(result.ranked) * 3 * 3
    assert 0 < best.error < result.null_error and best.unpredicted == 0.0


def test_two_actions_swapped_rank_below_the_right_one() -> None:
    result = search_mappings(source_instances(3000, 0), target_instances(300, 1))
    best = result.ranked[0]
    for t_name, scores in zip(TARGET.action_names, best.per_action, strict=True):
        assert scores[0].source_action == RIGHT[t_name]
        wrong = {s.source_action: s.error for s in scores[1:]}
        assert min(wrong.values()) > 1.5 * scores[0].error  # a clear margin, not a tie


def test_a_source_with_nothing_near_predicts_nothing() -> None:
    far = source_instances(500, 0)
    far = SourceInstances(SOURCE, far.state * [0.1, 0.1], far.action, far.reward, far.next_state * [0.1, 0.1],
                          far.terminated)  # fmt: skip
    result = search_mappings(far, target_instances(200, 1), SearchConfig(breadth=0.01))
    assert all(alt.unpredicted > 0.5 for alt in result.ranked)


def test_the_written_mapping_loads_and_serves_each_alternative_its_own_actions() -> None:
    source, target = source_instances(3000, 0), target_instances(300, 1)
    result = search_mappings(source, target)
    alternatives = (
        ((("speed", "vel"), ("where", "pos")), tuple(RIGHT.items())),
        ((("speed", "vel"),), (("forward", "stay"), ("reverse", "stay"), ("idle", "stay"))),
    )
    text = format_mapping(SOURCE, TARGET, alternatives, "made up")
    mapping = parse_mapping(tomllib.loads(text), SOURCE, TARGET, "made-up.toml")
    assert mapping.action_pairs == () and mapping.actions_of(1)[0] == ("forward", "stay")
    index = SourceIndex(mapping, source)
    forward = TARGET.action_index("forward")
    got = index.neighbours(target.state[:5], forward, k=6)
    stay, push = SOURCE.action_index("stay"), SOURCE.action_index("push")
    # every returned instance is a source instance of the action its alternative maps forward onto
    rows = {tuple(np.round(s, 12)): a for s, a in zip(source.state, source.action, strict=True)}
    for m in range(5):
        for j in range(6):
            if not got.valid[m, j]:
                continue
            st = got.states[m, j]
            if st[1] != target.state[m, 1]:  # `where` was mapped: alternative 1, forward -> push
                assert rows[(round(st[1], 12), round(st[0], 12))] == push
            else:  # only speed mapped: alternative 2, forward -> stay
                matches = [a for (p, v), a in rows.items() if round(v, 12) == round(st[0], 12)]
                assert stay in matches
    one = format_mapping(SOURCE, TARGET, tuple((alt.pairs, alt.actions) for alt in result.kept))
    assert "[actions]" in one and "state_alternatives.actions" not in one  # one shared table


def test_a_repeated_alternative_with_its_own_actions_is_refused() -> None:
    text = format_mapping(
        SOURCE,
        TARGET,
        ((((("speed", "vel"),)), tuple(RIGHT.items())), ((("speed", "vel"),), tuple(RIGHT.items()))),
    )
    with pytest.raises(ValueError, match="repeats"):
        parse_mapping(tomllib.loads(text), SOURCE, TARGET, "twice.toml")


def test_the_search_is_deterministic_with_a_seed() -> None:
    from pipeline.experiments.target_data import learn_alone

    spec = get_spec("mc2d-highpower")
    first = learn_alone(spec, 1, seed=3, agent="random")
    again = learn_alone(spec, 1, seed=3, agent="random")
    assert np.array_equal(first.state, again.state) and np.array_equal(first.action, again.action)
    source = learn_alone(get_spec("mc2d-standard"), 2, seed=4, agent="random")
    a, b = search_mappings(source, first), search_mappings(source, again)
    assert [(x.pairs, x.actions, x.error) for x in a.ranked] == [
        (x.pairs, x.actions, x.error) for x in b.ranked
    ]


def test_mapping_search_command_writes_a_mapping_that_learn_would_take(tmp_path: Path) -> None:
    def timbrel(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True, timeout=300
        )

    src, tgt = tmp_path / "src", tmp_path / "tgt"
    for task, out, episodes in (("mc2d-standard", src, "6"), ("mc2d-highpower", tgt, "2")):
        done = timbrel("record", "--task", task, "--episodes", episodes, "--out", str(out), "--quiet")
        assert done.returncode == 0, done.stderr
    found = tmp_path / "found.toml"
    ran = timbrel("mapping", "search", str(src), "--target", "mc2d-highpower", "--target-data", str(tgt),
                  "--out", str(found))  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    assert "candidates scored" in ran.stdout and f"wrote {found}" in ran.stdout
    mapping = parse_mapping(tomllib.loads(found.read_text()), get_spec("mc2d-standard"),
                            get_spec("mc2d-highpower"), str(found))  # fmt: skip
    assert mapping.alternatives
    wrong = timbrel("mapping", "search", str(src), "--target", "mc3d", "--target-data", str(tgt))
    assert wrong.returncode == 2 and "holds task 'mc2d-highpower'" in wrong.stderr
    assert "Traceback" not in wrong.stderr


def test_the_decomposed_search_finds_what_the_joint_search_finds() -> None:
    source, target = source_instances(2000, 0), target_instances(200, 1)
    best, scored = joint_search(source, target, SearchConfig())
    result = search_mappings(source, target)
    assert scored == len(result.ranked) * 3**3  # every alternative with every whole action table
    assert np.isclose(best, result.ranked[0].error)
