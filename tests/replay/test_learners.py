"""Fitted R-MAX in replay: `--rerun` on `timbrel learn` / `timbrel record`, and `value_snapshot()`."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

import pipeline
from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.core.loop import run_trial
from replay import LoggerConfig, open_logger
from replay.snapshot import check_snapshot
from replay.viewer import read_summary
from tests.agents.test_source import OPTIONS, StubSource
from tests.conftest import timbrel

from .conftest import columns

VALUE_ENTITIES = ("plane/value", "plane/value/range", "plane/sources", "mountain/sources")
TINY = {"points.x": 4, "grid_points": 3, "breadth": 0.3, "threshold": 2.0}


def assert_learner_recording(path: Path, steps: list[int]) -> None:
    """Every step and episode read back, the value views and status maps once per episode."""
    summary = read_summary(path)
    episodes = len(steps)
    assert (summary.episodes, summary.steps) == (episodes, sum(steps))
    assert summary.rows["/mountain/car"] == sum(steps)
    for entity in (*VALUE_ENTITIES, "episode/steps", "agent/known_fraction", "agent/source_fraction"):
        assert summary.rows[f"/{entity}"] == episodes, entity
    for action in ("left", "neutral", "right"):
        assert summary.rows[f"/status/{action}"] == episodes, action
    assert [s[0] for s in columns(path, "episode/steps")["Scalars:scalars"]] == steps
    known = [k[0] for k in columns(path, "agent/known_fraction")["Scalars:scalars"]]
    assert 0 < known[0] <= known[-1] <= 1  # the model only ever learns more


def test_learn_rerun_writes_a_fitted_rmax_recording(tmp_path: Path, rrd: Callable[[str], Path]) -> None:
    path = rrd("run.rrd")
    out = tmp_path / "run"
    args = ("--task", "mc2d-standard", "--episodes", "3", "--out", str(out), "--quiet")
    done = timbrel("learn", *args, "--rerun", str(path))
    assert done.returncode == 0, done.stderr
    assert f"timbrel replay {path}" in done.stdout
    steps = [row["steps"] for row in pq.read_table(out / "episodes.parquet").to_pylist()]
    assert_learner_recording(path, steps)
    assert json.loads((out / "config.json").read_text())["learn"]["rerun"] == str(path)


def test_record_rerun_writes_a_fitted_rmax_recording(tmp_path: Path, rrd: Callable[[str], Path]) -> None:
    path = rrd("record.rrd")
    ds = tmp_path / "ds"
    args = ("--task", "mc2d-standard", "--agent", "fitted-rmax", "--episodes", "2", "--out", str(ds))
    done = timbrel("record", *args, "--quiet", "--rerun", str(path))
    assert done.returncode == 0, done.stderr
    steps = [int(s[0]) for s in columns(path, "episode/steps")["Scalars:scalars"]]
    assert f"2 episodes, {sum(steps)} tuples" in done.stdout  # the dataset holds what was drawn
    assert_learner_recording(path, steps)


def test_rerun_path_errors_are_one_line(tmp_path: Path) -> None:
    done = timbrel("learn", "--task", "mc2d-standard", "--out", str(tmp_path), "--rerun", "run.txt")
    assert done.returncode == 2 and "must end in .rrd" in done.stderr and done.stderr.count("\n") == 1
    missing = str(tmp_path / "nowhere" / "r.rrd")
    done = timbrel("record", "--out", str(tmp_path / "ds"), "--rerun", missing)
    assert done.returncode == 2 and "does not exist" in done.stderr and done.stderr.count("\n") == 1


def test_learn_and_record_without_rerun_never_import_replay(tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from pipeline.cli import main\n"
        f"out = {str(tmp_path)!r}\n"
        "assert main(['learn', '--task', 'mc2d-standard', '--episodes', '1', '--out', out + '/run',\n"
        "             '--quiet', '--set', 'grid_points=3']) == 0\n"
        "assert main(['record', '--episodes', '1', '--out', out + '/ds', '--quiet']) == 0\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_bindings', 'replay')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def _tiny_agent(source: StubSource | None = None, options: dict | None = None) -> FittedRMaxAgent:
    spec = pipeline.tasks.get_spec("mc2d-standard")
    agent = make_agent("fitted-rmax", spec, 0, options or TINY, source)
    assert isinstance(agent, FittedRMaxAgent)
    return agent


def test_value_snapshot_is_the_agents_own_q_and_known_map() -> None:
    agent = _tiny_agent()
    spec = agent.task
    list(run_trial(pipeline.tasks.make(spec.id, seed=0), agent, 1, 0))
    snap = agent.value_snapshot()
    check_snapshot(spec, snap)
    assert snap.variables == ("x", "x_dot") and snap.q.shape == (4, 3, 3)
    np.testing.assert_allclose([a[[0, -1]] for a in snap.axes], np.column_stack([spec.low, spec.high]))
    m = agent.model
    for flat, scaled in enumerate(m.grid.states):
        i, j = m.grid.index[flat]
        raw = np.array([snap.axes[0][i], snap.axes[1][j]])
        np.testing.assert_allclose(raw, spec.unscale(scaled))
        np.testing.assert_allclose(snap.q[i, j], m.evaluate(raw, agent.V), atol=1e-9)
        assert (snap.known[i, j] == m.row_stats.known[:, flat]).all()
    assert snap.known.any() and not snap.known.all()
    assert np.all(snap.q[~snap.known] == agent.cfg.v_max) and np.all(snap.q[snap.known] < 0)
    assert not snap.from_source.any() and snap.source_states.shape == (0, 2) and len(snap.source_actions) == 0


def test_value_snapshot_does_not_change_learning() -> None:
    spec = pipeline.tasks.get_spec("mc2d-standard")
    plain, drawn = _tiny_agent(), _tiny_agent()
    a = list(run_trial(pipeline.tasks.make(spec.id, seed=3), plain, 2, 3))
    b = []
    for result in run_trial(pipeline.tasks.make(spec.id, seed=3), drawn, 2, 3):
        drawn.value_snapshot()
        b.append(result)
    assert [r.steps for r in a] == [r.steps for r in b]
    np.testing.assert_array_equal(plain.V, drawn.V)


def test_transfer_snapshot_shows_the_source_instances_used(rrd: Callable[[str], Path]) -> None:
    source = StubSource(w=0.3)  # four instances per (x, a) fill every row before any own data
    agent = _tiny_agent(source, {**OPTIONS, "transfer_guard": "none"})  # the paper's TIMBREL: it stays
    spec = agent.task
    before = agent.value_snapshot()
    assert before.from_source.all() and before.known.all()
    path = rrd("transfer.rrd")
    with open_logger(path, spec, LoggerConfig(plane_size=20), agent=agent) as logger:
        list(run_trial(pipeline.tasks.make(spec.id, seed=0), agent, 1, 0, [logger]))
    snap = agent.value_snapshot()  # after end_episode, as the logger sees it
    check_snapshot(spec, snap)
    assert snap.from_source.any() and not snap.from_source.all()  # own data displaced some
    m = len(snap.source_actions)
    assert snap.source_states.shape == (m, 2) and 0 < m <= 4 * 9 * 3
    assert set(snap.source_actions.tolist()) == {0, 1, 2}
    # The stub puts its instances at grid points shifted along velocity: target raw coordinates.
    np.testing.assert_allclose(
        np.sort(np.unique(snap.source_states[:, 1] - source.offset)), snap.axes[1], atol=1e-9
    )
    assert np.isin(np.round(snap.source_states[:, 0], 9), np.round(snap.axes[0], 9)).all()
    points = columns(path, "plane/sources")["Points2D:positions"]
    assert len(points) == 1 and len(points[0]) == m


def test_value_snapshot_fits_the_3d_task() -> None:
    spec = pipeline.tasks.get_spec("mc3d")
    agent = make_agent("fitted-rmax", spec, 0, {"points.x": 3, "points.y": 3, "grid_points": 2})
    snap = agent.value_snapshot()  # type: ignore[attr-defined]
    check_snapshot(spec, snap)
    assert snap.variables == spec.variable_names  # x, x_dot, y, y_dot
    assert snap.q.shape == (3, 2, 3, 2, spec.n_actions)
    assert not snap.known.any() and np.all(snap.q == 0.0)


def test_learn_trials_write_one_recording_per_seed(tmp_path: Path, rrd: Callable[[str], Path]) -> None:
    from pipeline.commands.learn import LearnConfig, main_trials

    paths = [rrd("run-seed-0.rrd"), rrd("run-seed-1.rrd")]
    cfg = LearnConfig(
        task="mc2d-standard", episodes=1, out=tmp_path / "runs", options=TINY, progress=False,
        rerun=tmp_path / "run.rrd",
    )  # fmt: skip
    main_trials(cfg, 2)
    assert not (tmp_path / "run.rrd").exists()
    for path in paths:
        assert read_summary(path).episodes == 1


def test_the_transfer_guard_has_its_own_plots(rrd: Callable[[str], Path]) -> None:
    # The stub's instances never end an episode: the values sink to the floor, and the default guard
    # switches the source off at the first step; the recording shows it under `guard/`.
    agent = _tiny_agent(StubSource(w=0.3), OPTIONS)
    path = rrd("guard.rrd")
    with open_logger(path, agent.task, LoggerConfig(plane_size=20), agent=agent) as logger:
        list(run_trial(pipeline.tasks.make(agent.task.id, seed=0), agent, 2, 0, [logger]))
    assert [s[0] for s in columns(path, "guard/source_off")["Scalars:scalars"]] == [1.0, 1.0]
    assert [s[0] for s in columns(path, "guard/dropped")["Scalars:scalars"]] == [0.0, 0.0]
    assert not any(entity.startswith("/agent/guard") for entity in read_summary(path).rows)
