"""`timbrel evaluate`: a finished run's greedy policy with learning off, on its own table.

Most runs here are on a task of this file, a walk on a line (x in [0, 1], left or right by 0.1, the goal
at x >= 1), built into a run folder as `timbrel learn` leaves one; one test learns mc2d-standard through
`timbrel learn` itself.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import cli, tasks
from pipeline.agents import make_agent
from pipeline.commands.learn import LearnConfig
from pipeline.commands.learn import main as learn
from pipeline.core.agent import Agent, Transition, freeze
from pipeline.core.loop import EpisodeResult, run_trial
from pipeline.experiments.evaluate import evaluate
from pipeline.experiments.saved_agent import load_agent, save_agent
from pipeline.experiments.table import append, empty_columns, write_table

WALK = tasks.TaskSpec(
    id="walk", gym_id="timbrel-test/Walk-v0", variables=(tasks.Variable("x", 0.0, 1.0),),
    actions=(tasks.Action("left"), tasks.Action("right")), max_episode_steps=30, reward_range=(-1.0, -1.0),
)  # fmt: skip


class Walk(gym.Env[np.ndarray, np.int64]):
    observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.x = 0.3 + 0.1 * float(self.np_random.random())
        return np.array([self.x]), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.x = min(max(self.x + (0.1 if action == 1 else -0.1), 0.0), 1.0)
        return np.array([self.x]), -1.0, self.x >= 1.0, False, {}


if WALK.gym_id not in gym.registry:
    gym.register(id=WALK.gym_id, entry_point=lambda **kwargs: Walk())


def finished_run(folder: Path, agent: str, episodes: int, options: dict[str, Any] | None = None) -> Agent:
    """A run folder of `agent` learning the walk for `episodes` episodes, as `timbrel learn` leaves one."""
    learner = make_agent(agent, WALK, 0, options)
    columns = empty_columns()
    for result in run_trial(tasks.make(WALK, seed=0), learner, episodes, seed=0):
        append(columns, result)
    folder.mkdir()
    write_table(columns, folder / "episodes.parquet")
    (folder / "config.json").write_text(json.dumps({"learn": {"episodes": episodes}}))
    (folder / "task.json").write_text(WALK.to_json())
    assert save_agent(folder / "agent.pkl", learner, WALK, episodes) is None
    return learner


class Starts:
    """A run hook: the first state of every episode."""

    def __init__(self) -> None:
        self.states: list[float] = []

    def on_transition(self, episode: int, step: int, transition: Transition) -> None:
        if step == 0:
            self.states.append(float(transition.state[0]))

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        pass


def table(path: Path) -> list[dict[str, Any]]:
    return pq.read_table(path).drop(["seconds"]).to_pylist()


def test_fitted_rmax_frozen_acts_greedily_and_learns_nothing(tmp_path: Path) -> None:
    finished_run(tmp_path / "run", "fitted-rmax", 6, {"grid_points": 6, "breadth": 0.4})
    agent: Any = load_agent(tmp_path / "run" / "agent.pkl").agent
    counts, V, C = [d.n for d in agent.model.data], agent.V.copy(), agent.C.copy()
    assert sum(counts) > 0
    found = list(run_trial(tasks.make(WALK, seed=5), freeze(agent), 4, seed=5))
    assert [d.n for d in agent.model.data] == counts  # no instance joined the model
    assert np.array_equal(agent.V, V) and np.array_equal(agent.C, C)  # nothing was re-planned
    assert all(r.success and r.stats == {} for r in found)  # the learnt policy walks right to the goal
    assert all(r.steps <= 7 for r in found)


def test_sarsa_frozen_keeps_its_weights_epsilon_and_random_numbers(tmp_path: Path) -> None:
    agent: Any = finished_run(tmp_path / "run", "sarsa", 3)
    theta, epsilon, rng = agent.theta.copy(), agent.epsilon, pickle.dumps(agent.rng)
    list(run_trial(tasks.make(WALK, seed=1), freeze(agent), 3, seed=1))
    assert np.array_equal(agent.theta, theta) and agent.epsilon == epsilon
    assert pickle.dumps(agent.rng) == rng  # epsilon 0: no random number drawn


def test_evaluate_is_deterministic_with_a_seed_and_writes_its_own_table(tmp_path: Path, capsys: Any) -> None:
    run = tmp_path / "run"
    finished_run(run, "fitted-rmax", 4, {"grid_points": 5})
    starts = Starts()
    done = evaluate(run, episodes=3, seed=2, hooks=[starts])
    assert [r.ret for r in evaluate(run, episodes=3, seed=2).results] == [r.ret for r in done.results]
    walk = tasks.make(WALK)
    assert starts.states == [float(walk.reset(seed=s)[0][0]) for s in (2, 3, 4)]  # episode i: seed 2 + i
    assert done.summary()["episodes"] == 3 and done.summary()["learnt episodes"] == 4
    assert cli.main(["evaluate", str(run), "--episodes", "3", "--seed", "2"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert line.startswith("fitted-rmax on walk after 4 episodes, learning off, seeds 2-4: 3 episodes")
    assert f"{done.summary()['successes']}/3 successes" in line
    rows = table(run / "evaluate-seed-2" / "episodes.parquet")
    assert [r["return"] for r in rows] == [r.ret for r in done.results]
    assert set(rows[0]) == {"episode", "steps", "return", "success"}
    summary = json.loads((run / "evaluate-seed-2" / "evaluation.json").read_text())
    assert summary["mean return"] == pytest.approx(np.mean([r.ret for r in done.results]))
    assert cli.main(["evaluate", str(run), "--episodes", "1", "--seed", "2"]) == 0  # replaces its own
    assert len(table(run / "evaluate-seed-2" / "episodes.parquet")) == 1


def test_learn_saves_its_agent_and_evaluate_runs_it(tmp_path: Path, capsys: Any) -> None:
    run = tmp_path / "run"
    cfg = LearnConfig(task="mc2d-standard", episodes=2, out=run, options={"grid_points": "3"}, progress=False)
    learn(cfg)
    assert load_agent(run / "agent.pkl").episodes == 2
    assert (
        cli.main(["evaluate", str(run), "--episodes", "2", "--seed", "1", "--out", str(tmp_path / "e")]) == 0
    )
    assert cli.main(["evaluate", str(run), "--episodes", "2", "--seed", "1"]) == 0
    assert table(run / "evaluate-seed-1" / "episodes.parquet") == table(tmp_path / "e" / "episodes.parquet")
    assert "mc2d-standard after 2 episodes" in capsys.readouterr().out
    learn(
        LearnConfig(**{**vars(cfg), "overwrite": True, "episodes": 1})
    )  # the run replaced: its evaluations go
    assert not (run / "evaluate-seed-1").exists() and (run / "agent.pkl").exists()


def one_line_error(argv: list[str], capsys: Any) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


def test_what_is_no_finished_run_with_an_agent_is_refused_in_one_line(tmp_path: Path, capsys: Any) -> None:
    run = tmp_path / "run"
    finished_run(run, "random", 2)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("x")
    assert "no such folder" in one_line_error(["evaluate", str(tmp_path / "nope")], capsys)
    assert "not a timbrel learn run folder" in one_line_error(["evaluate", str(other)], capsys)
    trials = tmp_path / "trials"
    (trials / "seed-0").mkdir(parents=True)
    (trials / "seed-0" / "config.json").write_text("{}")
    assert f"evaluate one of them, e.g. {trials / 'seed-0'}" in one_line_error(
        ["evaluate", str(trials)], capsys
    )
    out = ["--out", str(other)]
    assert "holds other files than an evaluation" in one_line_error(["evaluate", str(run), *out], capsys)
    (run / "config.json").write_text(json.dumps({"learn": {"episodes": 5}}))
    assert "an unfinished run (2 of 5 episodes)" in one_line_error(["evaluate", str(run)], capsys)
    (run / "config.json").write_text(json.dumps({"learn": {"episodes": 2}}))
    (run / "episodes.ckpt.pkl").write_bytes(b"")
    assert "unfinished run" in one_line_error(["evaluate", str(run)], capsys)
    (run / "episodes.ckpt.pkl").unlink()
    (run / "agent.pkl").rename(tmp_path / "agent.pkl")
    assert "no saved agent (agent.pkl" in one_line_error(["evaluate", str(run)], capsys)
    (run / "agent.pkl").write_bytes(b"not a pickle")
    assert "not a readable saved agent" in one_line_error(["evaluate", str(run)], capsys)
    (tmp_path / "agent.pkl").rename(run / "agent.pkl")
    assert cli.main(["evaluate", str(run), "--episodes", "2"]) == 0  # the random policy, as it is
    assert "--episodes: must be >= 1" in one_line_error(["evaluate", str(run), "--episodes", "0"], capsys)
