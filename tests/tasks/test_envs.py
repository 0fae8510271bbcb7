"""Contract tests over every Mountain Car task id (Gymnasium's tests/envs/test_envs.py pattern); the
Gymnasium families' are in test_families.py."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pipeline
from pipeline.tasks import TaskSpec, get_spec, make, mountain_car
from pipeline.tasks.mountain_car import PHYSICS

TASK_IDS = list(mountain_car.SPECS)


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_check_env_without_warnings(task_id: str) -> None:
    env = make(task_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def _rollout(task_id: str, seed: int, steps: int = 60) -> np.ndarray:
    env = make(task_id, seed=seed)
    obs, _ = env.reset()
    rng = np.random.default_rng(seed)
    trace = [obs]
    for _ in range(steps):
        obs, *_ = env.step(int(rng.integers(get_spec(task_id).n_actions)))
        trace.append(obs)
    return np.array(trace)


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_same_seed_same_rollout(task_id: str) -> None:
    np.testing.assert_array_equal(_rollout(task_id, 7), _rollout(task_id, 7))
    assert not np.array_equal(_rollout(task_id, 7)[0], _rollout(task_id, 8)[0])


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_pickle_round_trip(task_id: str) -> None:
    env = make(task_id, seed=3)
    env.reset()
    env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(1)
    b = clone.step(1)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:4] == b[1:4]


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_registered_id_truncates_at_500(task_id: str) -> None:
    env = gym.make(get_spec(task_id).gym_id)
    env.reset(seed=0)
    neutral = get_spec(task_id).action_index("neutral")
    for t in range(1, 501):
        _, reward, terminated, truncated, _ = env.step(neutral)
        assert reward == -1.0
        assert not terminated
        if t < 500:
            assert not truncated
    assert truncated


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_observations_are_float64_copies(task_id: str) -> None:
    env = make(task_id, seed=0).unwrapped
    obs, _ = env.reset()
    assert obs.dtype == np.float64
    nxt, *_ = env.step(0)
    nxt[:] = 99.0
    again, *_ = env.step(0)
    assert np.all(again < 1.0)


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_start_is_perturbed_per_trial_not_per_episode(task_id: str) -> None:
    spec = get_spec(task_id)
    env = make(task_id, seed=11)
    first, _ = env.reset()
    env.step(0)
    second, _ = env.reset()
    np.testing.assert_array_equal(first, second)
    base = np.array(PHYSICS[spec.id].start)
    delta = first - base
    positions = [spec.index(n) for n in ("x", "y") if n in spec.variable_names]
    velocities = [spec.index(n) for n in ("x_dot", "y_dot") if n in spec.variable_names]
    assert np.all(np.abs(delta[positions]) <= 0.005)
    assert np.all(delta[positions] != 0)
    assert np.all(delta[velocities] == 0)


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_task_spec_json_round_trip(task_id: str) -> None:
    spec = get_spec(task_id)
    again = TaskSpec.from_json(spec.to_json())
    assert again == spec
    assert again.description == spec.description


def test_task_spec_bad_json_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="not a valid TaskSpec"):
        TaskSpec.from_dict({"id": "x"})


def test_unknown_task_lists_the_ids() -> None:
    with pytest.raises(ValueError, match="mc2d-standard"):
        make("mc4d")


def test_import_registers_every_id() -> None:
    for spec in pipeline.tasks.SPECS.values():
        assert spec.gym_id in gym.registry
        assert gym.registry[spec.gym_id].max_episode_steps == spec.max_episode_steps
