"""Physics against values computed by hand from SPEC section 2, and policy-level checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.agents.simple import BangBangAgent
from pipeline.core.loop import run_episode
from pipeline.tasks import get_spec, make
from pipeline.tasks.physics import GRAVITY, step_dynamics, step_one


def _env(task_id: str):
    env = make(task_id, seed=0).unwrapped
    return env


def test_one_step_by_hand_2d() -> None:
    env = _env("mc2d-standard")
    env.reset(options={"state": [-0.5, 0.01]})
    obs, *_ = env.step(2)  # right
    v = 0.01 + 0.0007 - 0.0025 * math.cos(-1.5)
    assert obs[1] == pytest.approx(v, abs=1e-15)
    assert obs[0] == pytest.approx(-0.5 + v, abs=1e-15)


def test_gravity_pulls_towards_the_valley_bottom() -> None:
    env = _env("mc2d-standard")
    neutral = env.task.action_index("neutral")
    env.reset(options={"state": [0.0, 0.0]})  # right of the bottom (-pi/6): slope pulls left
    obs, *_ = env.step(neutral)
    assert obs[1] == pytest.approx(-0.0025)
    env.reset(options={"state": [-1.0, 0.0]})  # left of the bottom: pulls right
    obs, *_ = env.step(neutral)
    assert obs[1] == pytest.approx(-0.0025 * math.cos(-3.0)) and obs[1] > 0


def test_velocity_clipped() -> None:
    env = _env("mc2d-highpower")
    env.reset(options={"state": [-0.5, 0.0695]})
    obs, *_ = env.step(2)
    assert obs[1] == 0.07
    assert obs[0] == pytest.approx(-0.43)


def test_left_wall_2d_stops_the_car() -> None:
    env = _env("mc2d-standard")
    env.reset(options={"state": [-1.19, -0.05]})
    obs, *_ = env.step(0)
    assert obs[0] == -1.2
    assert obs[1] == 0.0


def test_2d_has_no_right_wall_stop() -> None:
    env = _env("mc2d-nogoal")
    env.reset(options={"state": [0.59, 0.05]})
    obs, *_ = env.step(2)
    v = 0.05 + 0.0007 - 0.0025 * math.cos(3 * 0.59)
    assert obs[0] == 0.6
    assert obs[1] == pytest.approx(v)


def test_both_walls_3d() -> None:
    env = _env("mc3d")
    spec = env.task
    ix, ixd, iy, iyd = (spec.index(n) for n in ("x", "x_dot", "y", "y_dot"))
    state = np.zeros(4)
    state[[ix, ixd, iy, iyd]] = [0.59, 0.05, -1.19, -0.05]
    env.reset(options={"state": state})
    obs, _, terminated, *_ = env.step(spec.action_index("neutral"))
    assert obs[ix] == 0.6 and obs[ixd] == 0.0
    assert obs[iy] == -1.2 and obs[iyd] == 0.0
    assert not terminated


def test_3d_actions_push_the_named_dimension() -> None:
    env = _env("mc3d")
    spec = env.task
    start = np.array([-math.pi / 6, 0.0, -math.pi / 6, 0.0])
    effects = {}
    for name in spec.action_names:
        env.reset(options={"state": start})
        obs, *_ = env.step(spec.action_index(name))
        effects[name] = obs - start
    g = -0.0025 * math.cos(3 * -math.pi / 6)  # ~0 at the valley bottom
    assert effects["east"][spec.index("x_dot")] == pytest.approx(0.0007 + g)
    assert effects["west"][spec.index("x_dot")] == pytest.approx(-0.0007 + g)
    assert effects["north"][spec.index("y_dot")] == pytest.approx(0.0007 + g)
    assert effects["south"][spec.index("y_dot")] == pytest.approx(-0.0007 + g)
    assert effects["east"][spec.index("y_dot")] == pytest.approx(g)


@pytest.mark.parametrize(
    ("task_id", "state", "goal"),
    [
        ("mc2d-standard", [0.49, 0.02], True),
        ("mc2d-standard", [0.40, 0.02], False),
        ("mc2d-nogoal", [0.49, 0.02], False),
        ("mc3d", [0.49, 0.02, 0.55, 0.0], True),
        ("mc3d", [0.49, 0.02, 0.3, 0.0], False),
    ],
)
def test_goal(task_id: str, state: list[float], goal: bool) -> None:
    env = _env(task_id)
    env.reset(options={"state": state})
    _, _, terminated, truncated, _ = env.step(env.task.action_index("neutral"))
    assert terminated is goal
    assert truncated is False


def _pump(task_id: str, seed: int = 0):
    env = make(task_id, seed=seed)
    return run_episode(env, BangBangAgent(get_spec(task_id)), 0, seed=seed)


def test_energy_pumping_reaches_the_goals() -> None:
    standard = _pump("mc2d-standard")
    highpower = _pump("mc2d-highpower")
    mc3d = _pump("mc3d")
    nogoal = _pump("mc2d-nogoal")
    assert standard.success and standard.steps < 500
    assert mc3d.success and mc3d.steps < 500
    assert highpower.success and highpower.steps < standard.steps
    assert not nogoal.success and nogoal.steps == 500


@pytest.mark.parametrize(
    ("state", "match"),
    [
        ([0.0], "2 values"),
        ([float("nan"), 0.0], "'x'"),
        ([0.0, 0.5], "'x_dot'.*outside"),
        ([-1.3, 0.0], "'x'.*outside"),
    ],
)
def test_bad_reset_state(state: list[float], match: str) -> None:
    env = make("mc2d-standard")
    with pytest.raises(ValueError, match=match):
        env.reset(options={"state": state})


def test_bad_reset_state_3d_names_the_variable() -> None:
    env = make("mc3d")
    with pytest.raises(ValueError, match="'y_dot'"):
        env.reset(options={"state": [0.0, 0.0, 0.0, float("inf")]})


@pytest.mark.parametrize("right_wall", [False, True])
def test_one_car_step_equals_the_vectorized_dynamics_bit_for_bit(right_wall: bool) -> None:
    """`step_one` (the environments' step) against `step_dynamics` (many cars), walls included."""
    rng = np.random.default_rng(0)
    n = 5000
    p, v = rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n)
    p[:50], v[:50], p[50:100], v[50:100] = -1.19, -0.05, 0.59, 0.05  # into each wall
    push = rng.choice([-1.0, 0.0, 1.0], n)
    want_p, want_v = step_dynamics(p, v, push, 0.001, GRAVITY, right_wall=right_wall)
    cars = zip(p.tolist(), v.tolist(), push.tolist(), strict=True)
    got = np.array([step_one(a, b, c, 0.001, GRAVITY, right_wall) for a, b, c in cars])
    assert np.array_equal(got[:, 0], want_p) and np.array_equal(got[:, 1], want_v)
    assert np.array_equal(np.signbit(got[:, 1]), np.signbit(want_v))
    assert (want_v[:50] == 0.0).all() and (want_v[50:100] == 0.0).all() == right_wall
