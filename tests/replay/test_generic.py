"""The generic view: a task with no Mountain Car anything, recorded, replayed and read back by name."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import pipeline
from pipeline.agents.simple import RandomAgent
from pipeline.cli import main
from pipeline.core.loop import run_trial
from pipeline.store import DatasetWriter, Recorder, RunInfo
from pipeline.tasks.spec import Action, TaskSpec, Variable
from replay import EpisodeLog, LoggerConfig, Snapshot, open_logger
from replay.generic import GenericView, projection_pairs, trajectory_strips
from replay.plane import Plane
from replay.timeline import Episodes
from replay.viewer import read_summary
from replay.views import MountainCarView, view_for

from .conftest import TupleRecorder, columns
from .test_logger import view_names

GYM_ID = "TimbrelTinyReplay-v0"
STEPS = 12


class TinyEnv(gym.Env[np.ndarray, np.int64]):
    """Three variables: `pos` walks by the action, `angle` turns 1.3 a step (wrapping), `speed` = |pos|."""

    def __init__(self, **kwargs: Any) -> None:
        self.observation_space = gym.spaces.Box(
            np.array([-1.0, -math.pi, 0.0]), np.array([1.0, math.pi, 1.0]), dtype=np.float64
        )
        self.action_space = gym.spaces.Discrete(2)
        self.state = np.zeros(3)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.state = np.array([0.0, float(self.np_random.uniform(-3, 3)), 0.0])
        return self.state.copy(), {}

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict]:
        pos = float(np.clip(self.state[0] + (0.1 if action == 0 else -0.1), -1.0, 1.0))
        angle = (self.state[1] + 1.3 + math.pi) % (2 * math.pi) - math.pi
        self.state = np.array([pos, angle, abs(pos)])
        return self.state.copy(), 1.0 if action == 0 else 0.0, False, False, {}


TINY = TaskSpec(
    id="tiny3",
    gym_id=GYM_ID,
    variables=(
        Variable("pos", -1.0, 1.0),
        Variable("angle", -math.pi, math.pi, "rad", 2 * math.pi),
        Variable("speed", 0.0, 1.0),
    ),
    actions=(Action("push"), Action("coast")),
    max_episode_steps=STEPS,
    reward_range=(0.0, 1.0),
    success="truncated",
    description="a tiny task of the test's own",
)

if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point=TinyEnv)


class ValueAgent(RandomAgent):
    """Random actions, and a `value_snapshot()` whose V is 10 * speed + pos over a 5 x 4 x 3 grid."""

    def value_snapshot(self) -> Snapshot:
        variables = ("speed", "pos", "angle")  # not the task's order: replay goes by name
        axes = (np.linspace(0, 1, 5), np.linspace(-1, 1, 4), np.linspace(-math.pi, math.pi, 3))
        speed, pos, _ = np.meshgrid(*axes, indexing="ij")
        q = np.stack([10 * speed + pos, 10 * speed + pos - 1], axis=-1)
        known = np.ones(q.shape, dtype=bool)
        return Snapshot(variables, axes, q, known, np.zeros(q.shape, dtype=bool))


def record(path: Path, agent: Any, episodes: int = 2) -> tuple[np.ndarray, list[int]]:
    """Log a run of `agent` on the tiny task; the states and actions of its steps."""
    recorder = TupleRecorder()
    with open_logger(path, TINY, LoggerConfig(plane_size=20), agent=agent) as logger:
        env = pipeline.tasks.make(TINY, seed=4)
        list(run_trial(env, agent, episodes, 4, [recorder, logger]))
    return np.array([t.state for _, _, t in recorder.rows]), [t.action for _, _, t in recorder.rows]


def spec_of(n: int) -> TaskSpec:
    return dataclasses.replace(TINY, variables=tuple(Variable(f"v{i}", 0.0, 1.0) for i in range(n)))


def test_projections_are_every_pair_up_to_four_variables_then_consecutive_pairs() -> None:
    assert projection_pairs(spec_of(1)) == []
    assert projection_pairs(spec_of(3)) == [("v0", "v1"), ("v0", "v2"), ("v1", "v2")]
    assert len(projection_pairs(spec_of(4))) == 6
    assert projection_pairs(spec_of(6)) == [(f"v{i}", f"v{i + 1}") for i in range(5)]


def test_only_the_mountain_car_family_gets_the_mountain_car_scenes() -> None:
    mc = pipeline.tasks.get_spec("mc2d-standard")
    assert isinstance(view_for(mc), MountainCarView)
    assert isinstance(view_for(dataclasses.replace(mc, family="")), GenericView)
    assert isinstance(view_for(dataclasses.replace(mc, id="my-car")), GenericView)  # physics unknown
    assert isinstance(view_for(TINY), GenericView)


def test_a_trajectory_is_cut_where_a_wrapping_variable_wraps_within_an_episode() -> None:
    def episode(number: int, first: int, angles: list[float]) -> EpisodeLog:
        states = np.array([[0.1 * i, a, 0.0] for i, a in enumerate(angles)])
        n = len(angles) - 1
        return EpisodeLog(
            number, first, states[:-1], np.zeros(n, dtype=np.int64), np.zeros(n), states[-1], True
        )

    eps = Episodes([episode(0, 0, [2.8, -2.9, -2.5, -2.0]), episode(1, 3, [3.0, 2.0, -3.0])])
    pieces, counts = trajectory_strips(Plane(TINY, "pos", "angle", 10), eps)
    assert counts == [2, 2] and [len(p) for p in pieces] == [1, 3, 2, 1]
    np.testing.assert_allclose(pieces[1][:, 0], [5.5, 6.0, 6.5])  # pos 0.1, 0.2, 0.3 of [-1, 1] in 10 pixels
    pieces, counts = trajectory_strips(Plane(TINY, "pos", "speed", 10), eps)
    assert counts == [1, 1] and [len(p) for p in pieces] == [4, 3]  # no wrapping variable


def test_a_task_of_its_own_records_its_variables_action_reward_and_projections(
    rrd: Callable[[str], Path],
) -> None:
    path = rrd("tiny.rrd")
    states, actions = record(path, RandomAgent(TINY, 4))
    total = len(actions)
    assert total == 2 * STEPS
    summary = read_summary(path)
    assert (summary.episodes, summary.steps) == (2, total)
    per_step = [
        "variables/pos",
        "variables/angle",
        "variables/speed",
        "action/index",
        "action/taken",
        "reward",
    ]
    per_step += [f"projections/{u}/{v}/state" for u, v in projection_pairs(TINY)]
    for entity in per_step:
        assert summary.rows[f"/{entity}"] == total, entity
    for u, v in projection_pairs(TINY):
        assert summary.rows[f"/projections/{u}/{v}/trajectory"] == 2
        assert f"/projections/{u}/{v}/axes" in summary.rows
    assert summary.rows["/episode/success"] == 2 and summary.rows["/episode/return"] == 2
    assert not any(e.startswith(("/mountain", "/plane", "/value/", "/status")) for e in summary.rows)

    angle = columns(path, "variables/angle")
    assert angle["step"] == list(range(total))
    np.testing.assert_allclose([a[0] for a in angle["Scalars:scalars"]], states[:, 1])
    assert [c[0] for c in columns(path, "action/taken")["Points2D:class_ids"]] == actions
    assert [r[0] for r in columns(path, "reward")["Scalars:scalars"]] == [1.0 - a for a in actions]
    assert [s[0] for s in columns(path, "episode/success")["Scalars:scalars"]] == [1.0, 1.0]  # lasted
    pixels = np.array([p[0] for p in columns(path, "projections/pos/speed/state")["Points2D:positions"]])
    np.testing.assert_allclose(pixels[:, 0], (states[:, 0] + 1) / 2 * 20, atol=1e-4)
    np.testing.assert_allclose(pixels[:, 1], (1 - states[:, 2]) * 20, atol=1e-4)  # v grows upwards
    strips = columns(path, "projections/pos/angle/trajectory")["LineStrips2D:strips"]
    assert len(strips[0]) > 1  # the angle wraps within an episode: more than one piece
    assert "pos x angle: visited states" in view_names(path) and "Action" in view_names(path)


def test_the_agents_value_is_drawn_along_the_episode_and_in_every_projection(
    rrd: Callable[[str], Path],
) -> None:
    path = rrd("tiny-value.rrd")
    states, _ = record(path, ValueAgent(TINY, 4))
    summary = read_summary(path)
    assert summary.rows["/value"] == len(states)
    values = np.array([v[0] for v in columns(path, "value")["Scalars:scalars"]])
    speed_grid, pos_grid = np.linspace(0, 1, 5), np.linspace(-1, 1, 4)
    nearest = lambda grid, x: grid[np.abs(grid[None, :] - x[:, None]).argmin(axis=1)]  # noqa: E731
    np.testing.assert_allclose(
        values, 10 * nearest(speed_grid, states[:, 2]) + nearest(pos_grid, states[:, 0])
    )
    for u, v in projection_pairs(TINY):
        assert summary.rows[f"/projections/{u}/{v}/value"] == 2
    image = columns(path, "projections/pos/speed/value")
    fmt = image["Image:format"][-1][0]
    pixels = np.array(image["Image:buffer"][-1][0], dtype=np.uint8).reshape(fmt["height"], fmt["width"], 3)
    assert pixels[:3].mean() > pixels[-3:].mean() + 50  # V grows with speed: bright at the top
    assert summary.rows["/agent/known_fraction"] == 2
    assert "pos x speed: visited states, value" in view_names(path)


def test_replay_turns_a_dataset_of_a_task_of_its_own_into_a_recording(
    tmp_path: Path, rrd: Callable[[str], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "ds"
    with DatasetWriter(folder, RunInfo(TINY, "random", {}, 5)) as writer:
        env = pipeline.tasks.make(TINY, seed=5)
        list(run_trial(env, RandomAgent(TINY, 5), 3, 5, [Recorder(writer)]))
    out = rrd("ds.rrd")
    assert main(["replay", str(folder), "--out", str(out), "--quiet"]) == 0
    assert f"3 episodes, {3 * STEPS} steps" in capsys.readouterr().out
    assert main(["replay", str(out), "--summary"]) == 0
    text = capsys.readouterr().out
    assert f"3 episodes, {3 * STEPS} steps" in text
    for entity in ("/variables/speed", "/action/taken", "/reward", "/projections/angle/speed/state"):
        assert entity in text, entity
    assert "/mountain" not in text
