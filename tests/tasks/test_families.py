"""The built-in Gymnasium families: their specs against Gymnasium's spaces, the parameters their
variants set (and what the environments derive from them), seeded episodes, their mappings, and
record / verify / learn on every one with a tiny budget."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import tasks
from pipeline.cli import main
from pipeline.tasks import gymnasium_families
from pipeline.transfer import find_mapping

FAMILY_TASKS = list(gymnasium_families.SPECS)


def test_every_family_task_is_a_builtin_and_valid() -> None:
    for task_id, spec in gymnasium_families.SPECS.items():
        assert tasks.SPECS[task_id] is spec
        assert tasks.check_spec(spec) == ""
        assert tasks.TaskSpec.from_json(spec.to_json()) == spec


@pytest.mark.parametrize("task_id", ["gym-mountaincar", "cartpole", "acrobot"])
def test_finite_ranges_are_gymnasiums_own_bounds(task_id: str) -> None:
    spec = tasks.SPECS[task_id]
    space = gym.make(spec.gym_id).observation_space
    assert isinstance(space, gym.spaces.Box)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    finite = np.isfinite(low)
    assert spec.max_episode_steps == gym.spec(spec.gym_id).max_episode_steps
    if task_id == "gym-mountaincar":  # float32's -1.2 and 0.07, as the paper's tasks state them
        np.testing.assert_allclose(spec.low, low, rtol=1e-6)
        return
    np.testing.assert_array_equal(spec.low[finite], low[finite])
    np.testing.assert_array_equal(spec.high[finite], high[finite])
    assert np.all(np.isfinite(spec.low)) and (task_id != "cartpole" or not finite.all())


def _rollout(task_id: str, seed: int, steps: int = 40) -> tuple[np.ndarray, list[float]]:
    env = tasks.make(task_id, seed=seed)
    spec = tasks.get_spec(task_id)
    obs, _ = env.reset()
    rng = np.random.default_rng(seed)
    trace, rewards = [obs], []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(int(rng.integers(spec.n_actions)))
        trace.append(obs)
        rewards.append(float(reward))
        if terminated or truncated:
            obs, _ = env.reset()
    return np.array(trace), rewards


@pytest.mark.parametrize("task_id", FAMILY_TASKS)
def test_seeded_episodes_repeat_and_stay_in_range(task_id: str) -> None:
    spec = tasks.get_spec(task_id)
    states, rewards = _rollout(task_id, 5)
    again, _ = _rollout(task_id, 5)
    np.testing.assert_array_equal(states, again)
    assert not np.array_equal(states[0], _rollout(task_id, 6)[0][0])
    assert states.dtype == np.float64
    assert np.all(states >= spec.low) and np.all(states <= spec.high)
    low, high = spec.reward_range
    assert all(low <= r <= high for r in rewards)


def test_cartpole_long_recomputes_what_cartpole_derives() -> None:
    plain: Any = tasks.make("cartpole").unwrapped
    long: Any = tasks.make("cartpole-long").unwrapped
    assert (plain.length, plain.polemass_length) == (0.5, pytest.approx(0.05))
    assert (long.length, long.polemass_length, long.total_mass) == (
        1.0,
        pytest.approx(0.1),
        pytest.approx(1.1),
    )
    # the longer pole falls more slowly: after the same pushes from the same start its angle is smaller
    a, b = _rollout("cartpole", 0, 8)[0], _rollout("cartpole-long", 0, 8)[0]
    np.testing.assert_array_equal(a[0], b[0])
    assert abs(b[-1, 2]) < abs(a[-1, 2])


def test_acrobot_light_sets_the_links_and_their_centres_of_mass() -> None:
    light: Any = tasks.make("acrobot-light").unwrapped
    plain: Any = tasks.make("acrobot").unwrapped
    assert (light.LINK_MASS_1, light.LINK_MASS_2, light.LINK_LENGTH_1, light.LINK_LENGTH_2) == (
        0.9,
        0.6,
        1.1,
        0.7,
    )
    np.testing.assert_allclose([light.LINK_COM_POS_1, light.LINK_COM_POS_2], [0.55, 0.35])
    assert (plain.LINK_COM_POS_1, plain.LINK_COM_POS_2) == (0.5, 0.5)  # Gymnasium's own


def test_acrobot_angles_observes_the_angles_of_acrobot() -> None:
    angles, six = _rollout("acrobot-angles", 3, 30)[0], _rollout("acrobot", 3, 30)[0]
    np.testing.assert_allclose(np.cos(angles[:, 0]), six[:, 0], atol=1e-6)
    np.testing.assert_allclose(np.sin(angles[:, 1]), six[:, 3], atol=1e-6)
    np.testing.assert_allclose(angles[:, 2:], six[:, 4:], atol=1e-5)
    spec = tasks.get_spec("acrobot-angles")
    assert [v.period for v in spec.variables] == [2 * math.pi, 2 * math.pi, None, None]


def test_gym_mountaincar_starts_anew_every_episode() -> None:
    env = tasks.make("gym-mountaincar", seed=0)
    first, _ = env.reset()
    steps = 0
    truncated = terminated = False
    while not (terminated or truncated):
        _, reward, terminated, truncated, _ = env.step(1)
        assert reward == -1.0
        steps += 1
    second, _ = env.reset()
    assert steps == 200 and truncated and first[0] != second[0]


IDENTITIES = [
    ("mc2d-standard", "gym-mountaincar"), ("gym-mountaincar", "mc2d-standard"), ("cartpole", "cartpole-long"),
    ("acrobot-light", "acrobot"),
]  # fmt: skip


@pytest.mark.parametrize(("source", "target"), IDENTITIES)
def test_each_family_has_a_mapping_to_its_partner(source: str, target: str) -> None:
    mapping = find_mapping(tasks.get_spec(source), tasks.get_spec(target))
    (alternative,) = mapping.alternatives
    assert [t for t, _ in alternative.pairs] == list(tasks.get_spec(target).variable_names)
    assert all(t == s for t, s in alternative.pairs)
    assert all(t == s for t, s in mapping.action_pairs)


def test_gymnasiums_mountain_car_is_a_source_for_mc3d() -> None:
    ours = find_mapping(tasks.get_spec("mc2d-standard"), tasks.get_spec("mc3d"))
    theirs = find_mapping(tasks.get_spec("gym-mountaincar"), tasks.get_spec("mc3d"))
    assert theirs.action_pairs == ours.action_pairs  # Table 1
    assert [a.pairs for a in theirs.alternatives] == [a.pairs for a in ours.alternatives]


@pytest.mark.parametrize("task_id", FAMILY_TASKS)
def test_record_verify_and_learn_with_the_baselines(task_id: str, tmp_path: Path) -> None:
    quiet = "--quiet"
    data = tmp_path / "data"
    assert main(["record", "--task", task_id, "--episodes", "1", "--out", str(data), quiet]) == 0
    assert main(["verify", str(data)]) == 0
    if task_id in ("cartpole-long", "acrobot-light"):  # their family's head learns below: same code
        return
    for agent in ("random", "sarsa"):
        out = tmp_path / agent
        assert (
            main(["learn", "--task", task_id, "--agent", agent, "--episodes", "1", "--out", str(out), quiet])
            == 0
        )
        (row,) = pq.read_table(out / "episodes.parquet").to_pylist()
        assert 0 < row["steps"] <= tasks.get_spec(task_id).max_episode_steps
    # the learnt policy, then the recording of the dataset, in the view for a task of any family
    assert main(["evaluate", str(tmp_path / "sarsa"), "--episodes", "1"]) == 0
    assert (tmp_path / "sarsa" / "evaluate-seed-0" / "episodes.parquet").exists()
    rrd = tmp_path / "data.rrd"
    assert main(["replay", str(data), "--out", str(rrd), quiet]) == 0
    assert main(["replay", str(rrd), "--summary"]) == 0


def test_fitted_rmax_learns_gym_mountaincar_from_the_papers_task(tmp_path: Path) -> None:
    source, out = tmp_path / "source", tmp_path / "run"
    assert (
        main(["record", "--task", "mc2d-standard", "--episodes", "1", "--out", str(source), "--quiet"]) == 0
    )
    assert main([
        "learn", "--task", "gym-mountaincar", "--episodes", "1", "--source", str(source),
        "--set", "grid_points=3", "--set", "transfer_guard=none", "--out", str(out), "--quiet",
    ]) == 0  # fmt: skip
    (row,) = pq.read_table(out / "episodes.parquet").to_pylist()
    assert 0 < row["steps"] <= 200 and row["source_instances"] > 0
