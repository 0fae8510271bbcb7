"""Reports in the task's own terms: steps (fewer is better) where every reward is -1, else return (more is
better), success by the task's rule. A made-up +1-per-step task, trial files written by `finish`."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from pipeline import tasks
from pipeline.analysis.measure import RETURN, STEPS, measure_for, measure_of
from pipeline.analysis.readings import summarize, write_summary
from pipeline.analysis.report import METRICS, ConditionResults, analyse, load_condition
from pipeline.experiments.paper import Claim, Experiment
from pipeline.experiments.trials import Condition, TrialJob, TrialOutcome, finish, marker_success
from pipeline.tasks.spec import Action, TaskSpec, Variable

BALANCE = TaskSpec(
    id="balance-test", gym_id="BalanceTest-v0", variables=(Variable("x", -1.0, 1.0),),
    actions=(Action("left"), Action("right")), max_episode_steps=50, reward_range=(1.0, 1.0),
    success="truncated",
)  # fmt: skip
"""+1 a step, success: lasting all 50 steps (as CartPole)."""

COST = TaskSpec(
    id="cost-test", gym_id="CostTest-v0", variables=(Variable("x", 0.0, 1.0),), actions=(Action("go"),),
    max_episode_steps=50, reward_range=(-1.0, -1.0),
)  # fmt: skip
"""-1 a step, success: terminating (as the paper's tasks)."""


@pytest.fixture
def known(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(tasks.SPECS, BALANCE.id, BALANCE)
    monkeypatch.setitem(tasks.SPECS, COST.id, COST)


def _write(folder: Path, condition: Condition, steps: np.ndarray, spec: TaskSpec) -> None:
    """Finished trials of `condition`, one per row of `steps`, with the rewards and success `spec` gives."""
    reward = spec.reward_range[0]
    for k, row in enumerate(steps.astype(int).tolist()):
        job = TrialJob(condition, k, k, folder / condition.slug, folder / "sources")
        job.folder.mkdir(parents=True, exist_ok=True)
        success = [spec.succeeded(s < spec.max_episode_steps, s >= spec.max_episode_steps) for s in row]
        columns = {
            "episode": list(range(len(row))), "steps": row, "return": [reward * s for s in row],
            "success": success, "seconds": [0.1] * len(row),
        }  # fmt: skip
        finish(job, TrialOutcome(columns, 5.0, {}))


def _experiment(task: str) -> Experiment:
    base = Condition(label="plain", task=task, agent="sarsa", episodes=20)
    other = Condition(label="longer", task=task, agent="sarsa", episodes=20)
    claims = (
        Claim("longer is better early", "early_mean", ("longer", "plain"), 20),
        Claim("longer is not worse", "not_worse", ("longer", "plain"), 0.05),
        Claim("longer succeeds", "success", ("longer",), 1.0),
        Claim("longer first succeeds early", "first_success", ("longer",), 10),
    )
    return Experiment(name="probe", title="Probe", conditions=(base, other), baseline="plain", claims=claims)


def _episodes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(plain, longer): `longer` lasts more steps from episode 5 on and reaches the limit of 50."""
    plain = rng.integers(10, 20, (4, 20)).astype(float)
    longer = plain.copy()
    longer[:, 4:] = 50
    return plain, longer


def _analysed(folder: Path, spec: TaskSpec) -> tuple[str, list[dict[str, str]], np.ndarray, np.ndarray]:
    """report.md and ttests.csv of the probe on task `spec`, and its (plain, longer) episodes' steps."""
    exp = _experiment(spec.id)
    plain, longer = _episodes(np.random.default_rng(0))
    for condition, steps in zip(exp.conditions, (plain, longer), strict=True):
        _write(folder, condition, steps, spec)
    text = analyse(exp, folder, exp.conditions, 4).read_text()
    return text, list(csv.DictReader((folder / "ttests.csv").open())), plain, longer


def test_a_task_not_of_steps_is_reported_by_its_return_higher_is_better(tmp_path: Path, known: None) -> None:
    text, rows, plain, longer = _analysed(tmp_path, BALANCE)
    assert "mean return, first 10 | mean return, last 10 | final policy succeeds |" in text
    assert "its return (higher is better); an episode succeeds when it lasts to its step limit" in text
    assert f"{longer.mean():.1f} vs {plain.mean():.1f} return per episode" in text
    # More return is better: the condition that lasts longer wins its t-tests and its claims.
    assert "| longer is better early |" in text and text.count("| yes |") == 4
    assert "goal" not in text.lower() and "steps" not in text.lower()
    assert {r["better"] for r in rows[1:]} == {"condition"}  # points 2.. : more return is better
    success = list(csv.DictReader((tmp_path / "success.csv").open()))
    assert success[1] == {
        "condition": "longer", "trials": "4", "final_policy_succeeds": "4", "ever_succeeded": "4",
        "median_first_success_episode": "5",
    }  # fmt: skip


def test_the_same_numbers_as_steps_flip_every_direction(tmp_path: Path, known: None) -> None:
    text, rows, _, _ = _analysed(tmp_path, COST)
    assert "mean steps, first 10 | mean steps, last 10 | final policy reaches goal |" in text
    assert "A trial succeeds when its last episode reaches the goal." in text
    assert text.count("| yes |") == 0  # more steps is worse, and no last episode ended before the limit
    assert {r["better"] for r in rows[1:]} == {"baseline"}
    assert next(csv.reader((tmp_path / "success.csv").open()))[2] == "final_policy_reaches_goal"


def test_metrics_test_one_sided_in_the_measures_direction() -> None:
    rng = np.random.default_rng(1)
    high, low = rng.normal(40, 1, (6, 30)), rng.normal(20, 1, (6, 30))

    def results(measure: object) -> dict[str, ConditionResults]:
        made = {}
        for label, values in (("high", high), ("low", low)):
            cond = Condition(label=label, task="any", agent="sarsa", episodes=30)
            made[label] = ConditionResults(cond, values, (True,) * 6, (1,) * 6, (1.0,) * 6, tuple(range(6)),
                                           measure)  # type: ignore[arg-type]  # fmt: skip
        return made

    claim = Claim("high is not worse", "not_worse", ("high", "low"), 0.05)
    assert METRICS["not_worse"](claim, results(RETURN), 10)[1] is True  # a higher return is not worse
    assert METRICS["not_worse"](claim, results(STEPS), 10)[1] is False  # more steps are
    better = Claim("high better everywhere", "better_points", ("high", "low"), 1.0)
    assert METRICS["better_points"](better, results(RETURN), 10)[0].startswith("3/3 points")
    assert METRICS["better_points"](better, results(STEPS), 10)[0].endswith("**worse** at 3/3 points")


def test_old_and_new_done_markers_read_alike() -> None:
    assert marker_success({"final_goal": True, "first_goal_episode": 9}) == (True, 10)
    assert marker_success({"final_success": False, "first_success_episode": None}) == (False, None)
    new = {"final_success": True, "first_success_episode": 0, "final_goal": True, "first_goal_episode": 0}
    assert marker_success(new) == (True, 1)


def test_the_measure_follows_the_spec_or_else_the_tables(known: None) -> None:
    assert measure_for(tasks.get_spec("mc3d")) == STEPS and measure_of(COST.id) == STEPS
    assert measure_of(BALANCE.id).per_episode == "return per episode"
    steps = [np.array([3.0, 5.0])]
    assert measure_of("gone-task", steps, [-steps[0]]).column == "steps"  # every reward was -1
    assert measure_of("gone-task", steps, [np.array([3.0, 4.0])]).column == "return"


def test_summaries_of_return_tasks_speak_of_success_and_keep_apart(tmp_path: Path, known: None) -> None:
    plain, longer = _episodes(np.random.default_rng(2))
    none = Condition(label="none", task=BALANCE.id, agent="sarsa", episodes=20)
    moved = Condition(label="moved", task=BALANCE.id, agent="sarsa", episodes=20,
                      source_dataset=Path("src"))  # fmt: skip
    _write(tmp_path / "probe", none, plain, BALANCE)
    _write(tmp_path / "probe", moved, longer, BALANCE)
    header, rows = summarize([tmp_path / "probe"], tmp_path)
    assert "success_trials_transfer" in header and not any("goal" in h for h in header)
    row = dict(zip(header, map(str, rows[0]), strict=True))
    assert row["transfer_1_20"] == f"{longer.mean():.1f}" and row["success_trials_transfer"] == "4"
    steps_csv = tmp_path / "readings.csv"
    steps_csv.write_text("folder,condition,goal_trials_none\n")
    with pytest.raises(ValueError, match=r"readings\.csv: holds a summary of other columns"):
        write_summary(rows, steps_csv, header)


def test_a_condition_of_an_unknown_task_is_read_from_its_tables(tmp_path: Path) -> None:
    cond = Condition(label="gone", task="not-a-known-task", agent="sarsa", episodes=20)
    _write(tmp_path, cond, np.full((2, 20), 30.0), BALANCE)
    r = load_condition(cond, tmp_path / cond.slug, 2)
    assert r.measure.column == "return" and r.values[0, 0] == 30.0 and r.final_successes == (False, False)
