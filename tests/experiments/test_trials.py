"""The trial runner: tables, done markers, resuming, transfer hooks, the local and Ray backends."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

import pipeline
from pipeline.commands.experiment import ExperimentConfig, plan, run_experiment
from pipeline.experiments import trials as trials_module
from pipeline.experiments.backends import BackendConfig
from pipeline.experiments.paper import SMOKE, Experiment
from pipeline.experiments.trials import Condition, SourceRecipe, TrialJob, run_trial_job

TINY = dataclasses.replace(
    SMOKE,
    name="tiny",
    conditions=tuple(dataclasses.replace(c, episodes=3) for c in SMOKE.conditions),
    trials=2,
)


def _cfg(tmp_path: Path, **backend: object) -> ExperimentConfig:
    return ExperimentConfig(name="tiny", out=tmp_path, backend=BackendConfig(**backend))  # type: ignore[arg-type]


def _starts(folder: Path) -> dict[str, int]:
    paths = sorted(folder.rglob("*.starts"))
    return {str(p.relative_to(folder)): len(p.read_text().splitlines()) for p in paths}


def test_inline_run_writes_tables_markers_and_outputs(tmp_path: Path) -> None:
    report = run_experiment(TINY, _cfg(tmp_path, workers=1))
    folder = tmp_path / "tiny"
    table = pq.read_table(folder / "sarsa" / "trial-01.parquet")
    assert table.column_names[:5] == ["episode", "steps", "return", "success", "seconds"]
    assert "epsilon" in table.column_names  # the agent's end_episode stats
    assert table.column("episode").to_pylist() == [0, 1, 2]
    assert table.column("epsilon").to_pylist()[1] == pytest.approx(0.0999)
    marker = json.loads((folder / "bang-bang" / "trial-00.json").read_text())
    assert marker["seed"] == 0 and marker["episodes"] == 3 and marker["final_goal"] is True
    root = Path(pipeline.__file__).resolve().parents[1]
    if (root / ".git").exists():  # the code that ran the trial, as git names it
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
        assert marker["commit"] == head.stdout.strip() and len(marker["commit"]) == 40
    assert json.loads((folder / "bang-bang" / "trial-01.json").read_text())["seed"] == 1
    for name in ("curves.png", "ttests.csv", "success.csv", "wall_time.csv", "report.md"):
        assert (folder / name).stat().st_size > 0
    text = report.read_text()
    assert "| Bang-bang | bang-bang | mc2d-standard | none | 2 | 3 |" in text
    assert "bang-bang beats random at every point | 1 | 1/1 points" in text
    assert not list(folder.rglob("*.partial.parquet"))


def test_rerun_skips_finished_trials_and_redoes_unfinished(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    folder = tmp_path / "tiny"
    (folder / "sarsa" / "trial-01.json").unlink()  # as if killed before it finished
    mtime = (folder / "random" / "trial-00.parquet").stat().st_mtime_ns
    _, todo, done = plan(TINY, _cfg(tmp_path))
    assert [j.key for j in todo] == ["sarsa/trial-01"] and len(done) == 5
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    starts = _starts(folder)
    assert starts.pop("sarsa/trial-01.starts") == 2
    assert set(starts.values()) == {1}  # nothing else ran again
    assert (folder / "random" / "trial-00.parquet").stat().st_mtime_ns == mtime


def test_finished_trials_of_another_run_are_refused(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    longer = dataclasses.replace(_cfg(tmp_path, workers=1), episodes=4)
    with pytest.raises(ValueError, match=r"holds another run \(episodes 3, not 4\)"):
        run_experiment(TINY, longer)


def test_partial_table_is_flushed_while_running(tmp_path: Path) -> None:
    cond = Condition(label="Sarsa", task="mc2d-standard", agent="sarsa", episodes=2)
    job = TrialJob(cond, 0, 0, tmp_path, tmp_path / "sources", flush_seconds=0.0)
    reports: list[int] = []
    outcome = run_trial_job(job, reports.append)
    assert sum(reports) == 2
    partial = pq.read_table(job.path(".partial.parquet"))
    assert partial.column("episode").to_pylist() == [0, 1] == outcome.columns["episode"]


def test_transfer_condition_with_an_agent_that_cannot_transfer_fails_clearly(tmp_path: Path) -> None:
    cond = Condition(
        label="TIMBREL",
        task="mc3d",
        agent="sarsa",
        episodes=2,
        source=SourceRecipe("mc2d-standard", "random", 2),
    )
    exp = Experiment(name="transfer", title="t", conditions=(cond,), baseline="TIMBREL", trials=1)
    with pytest.raises(ValueError, match=r"'sarsa' cannot use source instances"):
        run_experiment(exp, _cfg(tmp_path, workers=1))
    assert not (tmp_path / "transfer" / "timbrel" / "trial-00.json").exists()
    assert (tmp_path / "sources").exists()  # the source was recorded once, for the next try


def test_process_pool_backend(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=2))
    assert len(list((tmp_path / "tiny").rglob("trial-*.json"))) == 6
    assert set(_starts(tmp_path / "tiny").values()) == {1}


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (extra 'ray')")
def test_ray_backend_on_a_local_ray(tmp_path: Path) -> None:
    small = dataclasses.replace(TINY, trials=1)
    report = run_experiment(small, _cfg(tmp_path, backend="ray", workers=1))
    assert len(list((tmp_path / "tiny").rglob("trial-*.json"))) == 3
    assert "| Sarsa | sarsa | mc2d-standard | none | 1 | 3 |" in report.read_text()


class _Interrupt(Exception):
    pass


def test_checkpoint_resumes_a_trial_exactly(tmp_path: Path) -> None:
    cond = Condition(label="Sarsa", task="mc2d-highpower", agent="sarsa", episodes=8)
    whole = run_trial_job(TrialJob(cond, 0, 0, tmp_path / "a", tmp_path / "s", checkpoint_seconds=0))
    job = TrialJob(cond, 0, 0, tmp_path / "b", tmp_path / "s", flush_seconds=0.0, checkpoint_seconds=1e-9)
    seen: list[int] = []

    def report(n: int) -> None:
        seen.append(n)
        if sum(seen) >= 3:
            raise _Interrupt  # as if killed right after episode 3's checkpoint

    with pytest.raises(_Interrupt):
        run_trial_job(job, report)
    assert job.path(".ckpt.pkl").exists()
    resumed = run_trial_job(job)
    assert len(set(whole.columns["steps"])) > 2  # the curve moves: equality below means something
    for column in ("episode", "steps", "return", "success", "epsilon"):
        assert resumed.columns[column] == whole.columns[column], column
    starts = [json.loads(line) for line in job.path(".starts").read_text().splitlines()]
    assert [s["from_episode"] for s in starts] == [0, 3]


def test_unpicklable_agent_restarts_instead(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    cond = Condition(label="Sarsa", task="mc2d-standard", agent="sarsa", episodes=2)
    job = TrialJob(cond, 0, 0, tmp_path, tmp_path / "s", checkpoint_seconds=1e-9)
    real_make = trials_module.make_agent

    def make_unpicklable(*args: Any, **kwargs: Any) -> Any:
        agent = real_make(*args, **kwargs)
        agent.hook = lambda: None  # type: ignore[attr-defined]  # lambdas do not pickle
        return agent

    monkeypatch.setattr(trials_module, "make_agent", make_unpicklable)
    outcome = run_trial_job(job)
    assert outcome.columns["episode"] == [0, 1]
    assert not job.path(".ckpt.pkl").exists()
    assert "cannot be checkpointed" in capsys.readouterr().err


def test_report_counts_only_the_trials_asked_for(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    fewer = dataclasses.replace(_cfg(tmp_path, workers=1), trials=1)
    report = run_experiment(TINY, fewer).read_text()
    assert "| Sarsa | sarsa | mc2d-standard | none | 1 | 3 |" in report


def test_a_failing_trial_stops_the_experiment_with_its_error(tmp_path: Path) -> None:
    bad = Condition(label="Bad", task="mc2d-standard", agent="sarsa", episodes=2, options={"alpha": -1.0})
    exp = Experiment(name="bad", title="t", conditions=(bad,), baseline="Bad", trials=3)
    with pytest.raises(ValueError, match="alpha must be > 0"):
        run_experiment(exp, _cfg(tmp_path, workers=2))
    assert not list((tmp_path / "bad").rglob("trial-*.json"))


def test_a_trial_finished_by_another_experiment_is_reused_not_rerun(tmp_path: Path) -> None:
    run_experiment(TINY, _cfg(tmp_path, workers=1))
    bang = TINY.conditions[1]
    other = Experiment(
        name="other",
        title="t",
        conditions=(
            dataclasses.replace(bang, label="Bang-bang again"),
            dataclasses.replace(SMOKE.conditions[0]),
        ),
        baseline="Bang-bang again",
        trials=2,
    )
    cfg = dataclasses.replace(_cfg(tmp_path, workers=1), name="other")
    _, todo, done = plan(other, cfg)
    # Bang-bang (3 episodes) is the same recipe: reused; Random has 20 episodes here, another recipe.
    assert sorted(j.key for j in done) == ["bang-bang-again/trial-00", "bang-bang-again/trial-01"]
    assert sorted(j.key for j in todo) == ["random/trial-00", "random/trial-01"]
    folder = tmp_path / "other" / "bang-bang-again"
    marker = json.loads((folder / "trial-01.json").read_text())
    assert marker["reused_from"] == "tiny/bang-bang" and marker["seed"] == 1
    assert marker["condition"]["label"] == "Bang-bang again"
    original = pq.read_table(tmp_path / "tiny" / "bang-bang" / "trial-01.parquet")
    assert pq.read_table(folder / "trial-01.parquet").column("steps").equals(original.column("steps"))
    assert not (folder / "trial-01.starts").exists()  # never run here
    # A twin with another seed is not a twin.
    shifted = dataclasses.replace(cfg, seed=5)
    _, todo, _ = plan(dataclasses.replace(other, name="third"), shifted)
    assert {j.key for j in todo} >= {"bang-bang-again/trial-00", "bang-bang-again/trial-01"}


def test_a_local_worker_whose_driver_died_stops_at_its_next_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pipeline.experiments import backends

    job = TrialJob(TINY.conditions[0], 0, 0, tmp_path / "random", tmp_path / "sources")
    sent: list[tuple[str, int]] = []

    class Queue:
        def put(self, item: tuple[str, int]) -> None:
            sent.append(item)

    report = backends._reporter(job, Queue(), driver=os.getppid())
    report(2)
    assert sent == [(job.key, 2)]

    def exit_(code: int) -> None:
        raise SystemExit(code)

    monkeypatch.setattr(backends.os, "_exit", exit_)
    orphaned = backends._reporter(job, Queue(), driver=os.getppid() + 1)  # as if re-parented
    with pytest.raises(SystemExit) as stopped:
        orphaned(1)
    assert stopped.value.code == 3 and sent == [(job.key, 2)]


def test_a_transfer_condition_is_identified_by_its_index_settings(tmp_path: Path) -> None:
    recipe = SourceRecipe("mc2d-standard", "random", 2)
    paper = Condition(label="TIMBREL", task="mc3d", agent="fitted-rmax", episodes=1, source=recipe)
    nearest = dataclasses.replace(paper, index={"merge": "nearest"})
    # The defaults in effect are written out, so a later change of default cannot pass for them.
    assert paper.fingerprint()["index"] == {"merge": "pairs", "terminal": "source"}
    assert nearest.fingerprint()["index"] == {"merge": "nearest", "terminal": "source"}
    # Without transfer there is no index: such markers stay what they were before the field existed.
    plain = Condition(label="No transfer", task="mc3d", agent="fitted-rmax", episodes=1)
    assert "index" not in plain.fingerprint()
    # A trial finished with one merge does not count for the other.
    exp = Experiment(name="merge", title="t", conditions=(nearest,), baseline="TIMBREL", trials=1)
    folder = tmp_path / "merge" / "timbrel"
    folder.mkdir(parents=True)
    (folder / "trial-00.parquet").write_bytes(b"")
    marker = {"condition": nearest.fingerprint(), "seed": 0}
    (folder / "trial-00.json").write_text(json.dumps(marker))
    _, todo, done = plan(exp, _cfg(tmp_path, workers=1))
    assert (len(todo), len(done)) == (0, 1)
    paired = dataclasses.replace(exp, conditions=(paper,))
    refused = r"holds another run \(index \{'merge': 'nearest'.*not \{'merge': 'pairs'"
    with pytest.raises(ValueError, match=refused):
        plan(paired, _cfg(tmp_path, workers=1))
    # `--merge` reaches transfer conditions only.
    both = dataclasses.replace(exp, conditions=(paper, plain))
    cfg = dataclasses.replace(_cfg(tmp_path / "other", workers=1), index_options={"merge": "nearest"})
    conditions, _, _ = plan(both, cfg)
    assert conditions[0].index == {"merge": "nearest"} and conditions[1] == plain


def test_the_papers_figures_run_without_the_guard_and_keep_their_committed_trials() -> None:
    from pipeline.experiments.paper import GUARD
    from pipeline.experiments.registry import EXPERIMENTS
    from pipeline.experiments.settings import transfer_guard

    # The figures' transfer conditions ask for the paper's TIMBREL, and their fingerprints are what
    # they were before the guard existed (no `guard` key, empty options): committed trials still count.
    for exp in (EXPERIMENTS[n] for n in ("fig4a", "fig5a", "fig5b")):
        for c in exp.conditions:
            assert transfer_guard(c.agent, c.options) == "none" or not c.transfers
            assert c.fingerprint()["options"] == {} and "guard" not in c.fingerprint()
    committed = Path(pipeline.__file__).parents[1] / "datasets/results/fig5b"
    for c in EXPERIMENTS["fig5b"].conditions:
        marker = json.loads((committed / c.slug / "trial-00.json").read_text())
        assert marker["condition"] == c.fingerprint()
    # A transfer condition with the default guard, or one set by --set, says so; without transfer the
    # guard does nothing and leaves no trace.
    recipe = SourceRecipe("mc2d-nogoal", "fitted-rmax", 100)
    default = Condition(label="T", task="mc3d", agent="fitted-rmax", episodes=1, source=recipe)
    assert default.fingerprint()["guard"] == "on"
    plain = Condition(label="N", task="mc3d", agent="fitted-rmax", options={"transfer_guard": "on"})
    assert plain.fingerprint()["options"] == {} and "guard" not in plain.fingerprint()
    guarded = [c for c in GUARD.conditions if c.label.endswith(", guard")]
    assert len(guarded) == 3 and all(c.fingerprint()["guard"] == "on" for c in guarded)


@pytest.mark.parametrize(
    ("failure", "start"),
    [
        ("killed", "its worker process was killed"),  # by the kernel's OOM killer, or kill -9
        ("refused", "out of memory in its worker (Unable to allocate"),  # a limit refused an allocation
    ],
)
def test_a_worker_killed_or_out_of_memory_is_a_one_line_error_naming_the_trial(
    tmp_path: Path, failure: str, start: str
) -> None:
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    from pipeline.commands.errors import error_line
    from pipeline.experiments.backends import _result

    job = TrialJob(TINY.conditions[0], 3, 3, tmp_path / "random", tmp_path / "sources")
    future: Future[object] = Future()
    if failure == "killed":
        future.set_exception(BrokenProcessPool("A process in the process pool was terminated abruptly"))
    else:
        future.set_exception(
            MemoryError("Unable to allocate 262. MiB for an array with shape (79808, 5, 86)")
        )
    with pytest.raises(ChildProcessError) as caught:
        _result(future, job)  # type: ignore[arg-type]
    line = error_line(caught.value)
    assert line.startswith(f"{job.key}: {start}") and "rerun the command" in line
    assert isinstance(caught.value, OSError)  # the CLI's "machine's state" errors: exit 2, no traceback


def test_a_finished_trial_frees_its_agent_without_waiting_for_the_cyclic_collector(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A worker runs trial after trial: an agent kept alive by a reference cycle (the checkpoint's
    closure and the table) stayed until a cyclic collection, and workers held several trials' models."""
    import gc
    import weakref

    from pipeline.experiments import runner

    agents: list[weakref.ref[object]] = []
    start = runner.start

    def spy(*args: Any, **kwargs: Any) -> Any:
        ckpt = start(*args, **kwargs)
        agents.append(weakref.ref(ckpt.agent))
        return ckpt

    monkeypatch.setattr(runner, "start", spy)
    gc.disable()
    try:
        outcome = run_trial_job(TrialJob(TINY.conditions[0], 0, 0, tmp_path / "random", tmp_path / "sources"))
        del outcome
        assert agents and agents[0]() is None
    finally:
        gc.enable()


def test_a_checkpoint_from_other_learner_code_is_not_used(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The agents' tables change layout between versions: such a checkpoint restarts its run."""
    from pipeline.experiments.checkpoint import Checkpoint, agents_code, load_checkpoint, save_checkpoint

    fingerprint, path = {"label": "x"}, tmp_path / "trial-00.ckpt.pkl"
    ours = Checkpoint(fingerprint, 0, None, None, {"episode": [0]}, 1.0)  # type: ignore[arg-type]
    assert ours.code == agents_code()
    assert save_checkpoint(path, ours) is None
    loaded = load_checkpoint(path, fingerprint, 0)
    assert loaded is not None and loaded.columns == {"episode": [0]}
    older = dataclasses.replace(ours, code="0123456789ab")
    assert save_checkpoint(path, older) is None
    assert load_checkpoint(path, fingerprint, 0) is None
    assert "written by other learner code" in capsys.readouterr().err
