"""The `mapping-auto` experiment, tiny: its conditions, one trial of 2 episodes each, and its report."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import pytest

from pipeline.commands.experiment import ExperimentConfig, run_experiment
from pipeline.experiments import trials
from pipeline.experiments.backends import BackendConfig
from pipeline.experiments.mapping_transfer import AUTO_LABEL, AUTO_TABLE_1, MAPPING, MAPPING_AUTO
from pipeline.experiments.registry import EXPERIMENTS, resolve
from pipeline.experiments.reproduce import condition_from_fingerprint
from pipeline.experiments.trials import Condition, SourceRecipe, TrialJob


def test_mapping_auto_is_hidden_and_only_its_searching_condition_has_the_new_keys() -> None:
    assert EXPERIMENTS["mapping-auto"] is MAPPING_AUTO and MAPPING_AUTO not in resolve("all")
    table1, auto = MAPPING_AUTO.conditions
    assert "mapping_episodes" not in table1.fingerprint() and table1.fingerprint()["mapping"] is None
    assert auto.fingerprint()["mapping"] == "auto" and auto.fingerprint()["mapping_episodes"] == 1
    assert all("mapping_episodes" not in c.fingerprint() for c in MAPPING.conditions)
    rebuilt = condition_from_fingerprint(auto.fingerprint())  # as `timbrel reproduce` does
    assert rebuilt.fingerprint() == auto.fingerprint() and rebuilt.searches
    with pytest.raises(ValueError, match="needs a source"):
        Condition(label="A", task="mc3d", agent="fitted-rmax", mapping="auto")
    with pytest.raises(ValueError, match="mapping_episodes is for mapping 'auto'"):
        dataclasses.replace(table1, mapping_episodes=2)


def test_a_tiny_mapping_auto_runs_and_reports_what_each_trial_chose(tmp_path: Path) -> None:
    # The experiment's recipe on a task whose right mapping is known (mc2d-highpower: the identity), with
    # that mapping written out for its fixed-mapping condition, a 2-episode source and a 3x3 grid.
    identity = tmp_path / "identity.toml"
    identity.write_text(_IDENTITY)
    source = SourceRecipe("mc2d-standard", "fitted-rmax", 2)
    fixed, searching = (
        dataclasses.replace(c, task="mc2d-highpower", source=source) for c in MAPPING_AUTO.conditions
    )
    tiny = dataclasses.replace(
        MAPPING_AUTO, conditions=(dataclasses.replace(fixed, mapping=identity), searching)
    )
    cfg = ExperimentConfig(
        name=tiny.name, trials=1, episodes=2, out=tmp_path, backend=BackendConfig(workers=1),
        rmax_options={"grid_points": 3}, progress=False,
    )  # fmt: skip
    report = run_experiment(tiny, cfg).read_text()
    folder = tmp_path / "mapping-auto"
    marker = json.loads((folder / searching.slug / "trial-00.json").read_text())
    assert marker["episodes"] == 2 and marker["condition"]["mapping"] == "auto"
    assert (
        marker["agent_params"]["mapping_chosen"]
        == "x->x, x_dot->x_dot (left->left, neutral->neutral, right->right)"
    )
    ranked = json.loads((folder / searching.slug / "trial-00.mapping-search.json").read_text())
    assert ranked["target_task"] == "mc2d-highpower" and ranked["kept"] == ["x->x, x_dot->x_dot"]
    chosen = (folder / searching.slug / "trial-00.mapping.toml").read_text()
    assert tomllib.loads(chosen)["state_alternatives"] == [{"x": "x", "x_dot": "x_dot"}]
    assert not list((folder / fixed.slug).glob("*.mapping*"))  # the fixed mapping's trials search nothing
    assert AUTO_LABEL in report and AUTO_TABLE_1 in report and "not worse than Table 1" in report
    assert "## The mappings the trials chose" in report
    rows = [line for line in report.splitlines() if line.startswith("| 0 | 0 | 1 |")]
    # No built-in mapping for the pair: the report cannot say whether the chosen one is it.
    chose = "| x->x, x_dot->x_dot (left->left, neutral->neutral, right->right) | ? |"
    assert len(rows) == 1 and chose in rows[0], rows
    # Another experiment with the same trial reuses it, with the search's files.
    again = dataclasses.replace(tiny, name="again")
    assert chose in run_experiment(again, dataclasses.replace(cfg, name="again")).read_text()
    copied = tmp_path / "again" / searching.slug
    assert (
        json.loads((copied / "trial-00.json").read_text())["reused_from"] == f"mapping-auto/{searching.slug}"
    )
    assert (copied / "trial-00.mapping.toml").read_text() == chosen


_IDENTITY = """source_task = "mc2d-standard"
target_task = "mc2d-highpower"

[actions]
left = "left"
neutral = "neutral"
right = "right"

[[state_alternatives]]
x = "x"
x_dot = "x_dot"
"""


def test_two_workers_recording_one_source_keep_the_first_whole_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The experiment's two conditions share a source recipe: with one trial each, two workers record the
    # same source (recipe and seed) at once, and the one that finishes second keeps the first's dataset.
    recipe = SourceRecipe("mc2d-standard", "fitted-rmax", 1)
    condition = Condition(label="T", task="mc3d", agent="fitted-rmax", source=recipe)
    job = TrialJob(condition, 0, 0, tmp_path / "c", tmp_path / "sources")
    theirs = tmp_path / "sources" / recipe.slug / "seed-0"
    real = trials.recording

    def racing(out: Path, *args: Any, **kwargs: Any) -> Any:
        theirs.mkdir(parents=True)
        (theirs / ".complete").write_text("the other worker's")
        return real(out, *args, **kwargs)

    monkeypatch.setattr(trials, "recording", racing)
    assert trials.source_dataset(job) == theirs
    assert (theirs / ".complete").read_text() == "the other worker's"
    assert [p.name for p in theirs.parent.iterdir()] == ["seed-0"]  # no temporary folder left
