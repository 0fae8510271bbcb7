"""The run logger: recordings verify, and read back with rerun's own reader hold what was run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import pipeline
from pipeline.agents.simple import BangBangAgent
from pipeline.core.agent import Transition
from pipeline.core.loop import run_trial
from replay import EpisodeLog, LoggerConfig, open_logger
from replay.viewer import read_summary

from .conftest import SnapshotAgent, TupleRecorder, columns

PER_STEP = ("mountain/car", "mountain/action", "plane/car")
PER_EPISODE = ("mountain/trajectory", "plane/trajectory", "episode/steps", "episode/return")
STATIC = ("mountain", "mountain/goal", "plane/axes", "run/info", "status")


def run(task_id: str, agent, episodes: int, path: Path, config: LoggerConfig | None = None):
    task = pipeline.tasks.get_spec(task_id)
    recorder = TupleRecorder()
    with open_logger(path, task, config, agent=agent) as logger:
        results = list(
            run_trial(pipeline.tasks.make(task_id, seed=1), agent, episodes, 1, [recorder, logger])
        )
    return results, recorder


@pytest.mark.parametrize("batch_steps", [1, 300, 5000])
def test_2d_run_reads_back_with_every_step_and_episode(rrd: Callable[[str], Path], batch_steps: int) -> None:
    path = rrd("run.rrd")
    task = pipeline.tasks.get_spec("mc2d-standard")
    config = LoggerConfig(batch_steps=batch_steps)  # every episode alone, in pairs, all at close
    results, recorder = run("mc2d-standard", BangBangAgent(task), 3, path, config)
    total = sum(r.steps for r in results)
    summary = read_summary(path)
    assert summary.application_id == "timbrel"
    assert (summary.episodes, summary.steps) == (3, total)
    for entity in PER_STEP:
        assert summary.rows[f"/{entity}"] == total, entity
    for entity in PER_EPISODE:
        assert summary.rows[f"/{entity}"] == 3, entity
    for entity in STATIC:
        assert f"/{entity}" in summary.rows, entity
    assert not any(e.startswith("/plane/value") or e.startswith("/status/") for e in summary.rows)

    car = columns(path, "mountain/car")
    assert car["step"] == list(range(total))
    xs = np.array([p[0][0] for p in car["Points2D:positions"]])
    np.testing.assert_allclose(xs, [t.state[0] for _, _, t in recorder.rows], atol=1e-6)
    heights = np.array([p[0][1] for p in car["Points2D:positions"]])
    np.testing.assert_allclose(heights, -np.sin(3 * xs), atol=1e-5)  # 2D views point y down
    steps = columns(path, "episode/steps")
    assert steps["episode"] == [0, 1, 2]
    assert [s[0] for s in steps["Scalars:scalars"]] == [r.steps for r in results]
    classes = columns(path, "mountain/action")["Arrows2D:class_ids"]
    assert [c[0] for c in classes] == [t.action for _, _, t in recorder.rows]


def test_3d_run_draws_the_surface_and_the_car_on_it(rrd: Callable[[str], Path]) -> None:
    path = rrd("run3d.rrd")
    task = pipeline.tasks.get_spec("mc3d")
    results, recorder = run("mc3d", BangBangAgent(task), 2, path)
    summary = read_summary(path)
    assert (summary.episodes, summary.steps) == (2, sum(r.steps for r in results))
    mesh = columns(path, "mountain")
    assert any(name.startswith("Mesh3D:") for name in mesh)
    car = np.array([p[0] for p in columns(path, "mountain/car")["Points3D:positions"]])
    states = np.array([t.state for _, _, t in recorder.rows])
    x, y = states[:, task.index("x")], states[:, task.index("y")]
    np.testing.assert_allclose(car[:, 0], x, atol=1e-6)
    np.testing.assert_allclose(car[:, 1], y, atol=1e-6)
    np.testing.assert_allclose(car[:, 2], np.sin(3 * x) + np.sin(3 * y) + 0.05, atol=1e-5)


def segmentation(path: Path, entity: str) -> list[np.ndarray]:
    cols = columns(path, entity)
    images = []
    for buffer, fmt in zip(cols["SegmentationImage:buffer"], cols["SegmentationImage:format"], strict=True):
        fmt = fmt[0]
        images.append(np.array(buffer[0], dtype=np.uint8).reshape(fmt["height"], fmt["width"]))
    return images


def test_value_snapshot_is_drawn_once_per_episode(rrd: Callable[[str], Path]) -> None:
    path = rrd("rmax.rrd")
    agent = SnapshotAgent("mc2d-standard")
    run("mc2d-standard", agent, 2, path, LoggerConfig(plane_size=40))
    assert agent.calls == 2
    summary = read_summary(path)
    for entity in (
        "plane/value",
        "plane/sources",
        "mountain/sources",
        "agent/known_fraction",
        "agent/planning_sweeps",
    ):
        assert summary.rows[f"/{entity}"] == 2, entity
    for name in agent.task.action_names:
        assert summary.rows[f"/status/{name}"] == 2, name

    status = segmentation(path, "status/left")[-1]
    assert status.shape == (40, 40)
    centres_x = -1.2 + (np.arange(40) + 0.5) / 40 * 1.8
    centres_v = 0.07 - (np.arange(40) + 0.5) / 40 * 0.14  # top row: highest velocity
    far_left, far_right = centres_x < -0.2, centres_x > 0.2
    assert (status[:, far_left] == 0).all()  # optimistic
    assert (status[centres_v < -0.01][:, far_right] == 1).all()  # known from own instances
    assert (status[centres_v > 0.01][:, far_right] == 2).all()  # filled by source instances

    value = columns(path, "plane/value")
    fmt = value["Image:format"][-1][0]
    image = np.array(value["Image:buffer"][-1][0], dtype=np.uint8).reshape(fmt["height"], fmt["width"], 3)
    assert image[:5].mean() > image[-5:].mean() + 50  # Q grows with velocity: bright at the top
    known = columns(path, "agent/known_fraction")["Scalars:scalars"][-1][0]
    assert known == pytest.approx(np.mean(np.linspace(-1.2, 0.6, 9) >= 0))
    sources = columns(path, "plane/sources")["Points2D:positions"][-1]
    assert len(sources) == 3


def view_names(path: Path) -> set[str]:
    """Names of the views in the recording's default blueprint."""
    reader = RrdReader(path)
    names: set[str] = set()
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        for column in batch.schema.names:
            if column.endswith(":display_name"):
                names.update(str(v[0]) for v in batch.column(column).to_pylist() if v)
    return names


def test_blueprint_lays_out_value_views_only_for_snapshot_agents(rrd: Callable[[str], Path]) -> None:
    task = pipeline.tasks.get_spec("mc2d-standard")
    plain, rmax = rrd("plain.rrd"), rrd("rmax.rrd")
    run("mc2d-standard", BangBangAgent(task), 1, plain)
    run("mc2d-standard", SnapshotAgent("mc2d-standard"), 1, rmax)
    assert "Mountain: car, action, trajectory, goal" in view_names(plain)
    assert not any("status" in n for n in view_names(plain))
    assert {f"{a}: status" for a in task.action_names} <= view_names(rmax)


def test_value_snapshot_in_3d_uses_position_slices(rrd: Callable[[str], Path]) -> None:
    path = rrd("rmax3d.rrd")
    run("mc3d", SnapshotAgent("mc3d"), 1, path, LoggerConfig(plane_size=30))
    status = segmentation(path, "status/north")[-1]
    centres_x = -1.2 + (np.arange(30) + 0.5) / 30 * 1.8
    assert (status[:, centres_x < -0.2] == 0).all()
    assert (status[:, centres_x > 0.2] == 1).all()  # the zero-velocity slice has x_dot = 0: not source


def test_bad_snapshot_is_a_clear_error(rrd: Callable[[str], Path]) -> None:
    class Wrong(SnapshotAgent):
        def value_snapshot(self):
            snap = super().value_snapshot()
            return type(snap)(("x", "v"), snap.axes, snap.q, snap.known, snap.from_source)

    with pytest.raises(ValueError, match=r"variables \['x', 'v'\] must name each of"):
        run("mc2d-standard", Wrong("mc2d-standard"), 1, rrd("bad.rrd"))


def test_close_writes_the_unfinished_episode_and_is_idempotent(rrd: Callable[[str], Path]) -> None:
    path = rrd("partial.rrd")
    task = pipeline.tasks.get_spec("mc2d-standard")
    logger = open_logger(path, task)
    env = pipeline.tasks.make("mc2d-standard", seed=0)

    class Stop(TupleRecorder):
        def on_transition(self, episode: int, step: int, transition: Transition) -> None:
            if step == 10:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        list(run_trial(env, BangBangAgent(task), 1, 0, [Stop(), logger]))
    logger.close()
    logger.close()
    summary = read_summary(path)
    assert (summary.episodes, summary.steps) == (1, 10)
    one = EpisodeLog(5, 10, np.zeros((1, 2)), np.zeros(1, dtype=np.int64), -np.ones(1), np.zeros(2), False)
    with pytest.raises(RuntimeError, match="closed"):
        logger.log_episode(one)


def test_bad_paths_and_configs_are_clear_errors(tmp_path: Path) -> None:
    task = pipeline.tasks.get_spec("mc2d-standard")
    with pytest.raises(ValueError, match=r"must end in \.rrd"):
        open_logger(tmp_path / "run.txt", task)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        open_logger(tmp_path / "missing" / "run.rrd", task)
    with pytest.raises(ValueError, match="plane_size"):
        LoggerConfig(plane_size=1)


def test_episode_numbers_follow_the_runner_when_appending(rrd: Callable[[str], Path]) -> None:
    path = rrd("append.rrd")
    task = pipeline.tasks.get_spec("mc2d-standard")
    with open_logger(path, task) as logger:
        env = pipeline.tasks.make(task.id, seed=0)
        results = list(run_trial(env, BangBangAgent(task), 2, 0, [logger], first_episode=5))
    steps = columns(path, "episode/steps")
    assert steps["episode"] == [5, 6]
    assert steps["step"] == [results[0].steps - 1, results[0].steps + results[1].steps - 1]
