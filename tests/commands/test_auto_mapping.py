"""`learn --mapping auto`: learn alone, search the mapping from those episodes, transfer through it.

The committed sample source (5 mc2d-standard episodes) and mc2d-highpower, whose right mapping is the
identity, on a 3x3 grid: a run of 3 episodes takes about a second.
"""

from __future__ import annotations

import json
import math
import pickle
import tomllib
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

import pipeline
from pipeline import cli, tasks
from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.commands.learn import LearnConfig, main
from pipeline.core.loop import run_episode
from pipeline.experiments import runner
from pipeline.experiments.auto_mapping import AutoMapping
from pipeline.transfer import from_dataset, load_mapping

SAMPLE = Path(pipeline.__file__).parents[1] / "datasets/samples/mc2d-standard-5"
LEARN = ("learn", "--task", "mc2d-highpower", "--quiet")
RUN = (*LEARN, "--set", "grid_points=3")
AUTO = ("--source", SAMPLE, "--mapping", "auto")
IDENTITY = ((("x", "x"), ("x_dot", "x_dot")), (("left", "left"), ("neutral", "neutral"), ("right", "right")))


def _table(out: Path) -> list[dict[str, Any]]:
    """The run's table without wall seconds (which no two runs share), NaN as None (NaN != NaN)."""
    rows = pq.read_table(out / "episodes.parquet").drop(["seconds"]).to_pylist()
    return [{k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()} for r in rows]


def _cfg(out: Path, **fields: Any) -> LearnConfig:
    base: dict[str, Any] = dict(
        task="mc2d-highpower", episodes=3, out=out, options={"grid_points": "3"}, source=SAMPLE,
        mapping="auto", progress=False,
    )  # fmt: skip
    return LearnConfig(**{**base, **fields})


def test_learn_searches_the_mapping_after_one_episode_then_transfers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert cli.main([*map(str, RUN), "--episodes", "3", *map(str, AUTO), "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "curve.png, mapping-search.json, mapping.toml" in printed.out
    said = [line for line in printed.err.splitlines() if "mapping auto" in line]
    assert len(said) == 1 and "after 1 episode(s) alone: chose x->x, x_dot->x_dot" in said[0], said
    rows = _table(out)
    assert [r["episode"] for r in rows] == [0, 1, 2]  # the episode alone is the run's first
    assert rows[0]["source_rows"] == 0 and rows[1]["source_rows"] > 0  # transfer from the second on
    spec, source = tasks.get_spec("mc2d-highpower"), tasks.get_spec("mc2d-standard")
    chosen = load_mapping(out / "mapping.toml", source, spec)  # the built-in format, loadable
    assert [(alt.pairs, chosen.actions_of(j)) for j, alt in enumerate(chosen.alternatives)] == [IDENTITY]
    ranked = json.loads((out / "mapping-search.json").read_text())
    best = ranked["ranked"][0]
    assert (tuple(best["alternative"].items()), tuple(best["actions"].items())) == IDENTITY
    assert ranked["kept"] == ["x->x, x_dot->x_dot"] and ranked["target_instances"] == rows[0]["steps"]
    assert len(ranked["ranked"]) > 1 and ranked["scored"] == len(ranked["ranked"]) * 3 * 3
    config = json.loads((out / "config.json").read_text())
    assert config["learn"]["mapping"] == "auto" and config["learn"]["mapping_episodes"] == 1


def test_bad_use_of_mapping_auto_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bad"
    for args, message in [
        (
            ("--mapping", "auto"),
            "--mapping auto searches the mapping from a source dataset: add --source DIR",
        ),
        (("--source", SAMPLE, "--mapping-episodes", "2"), "--mapping-episodes is for --mapping auto"),
        ((*AUTO, "--mapping-episodes", "3"), "--mapping-episodes 3 leaves no episode of the 3"),
        ((*AUTO, "--mapping-episodes", "0"), "--mapping-episodes: must be >= 1"),
        ((*AUTO, "--agent", "random"), "agent 'random' cannot"),
    ]:
        capsys.readouterr()
        code = cli.main([*LEARN, "--episodes", "3", "--out", str(out), *map(str, args)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.count("\n") == 0 and message in err and "Traceback" not in err, err
        assert not out.exists()


def test_a_run_stopped_after_the_switch_resumes_with_the_chosen_mapping(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    reference, out = tmp_path / "reference", tmp_path / "stopped"
    main(_cfg(reference, episodes=2))
    real = runner.run_episode

    def stopping(env: Any, agent: Any, episode: int, *args: Any, **kwargs: Any) -> Any:
        if episode == 1:  # the episode alone and the switch are done and checkpointed
            raise KeyboardInterrupt
        return real(env, agent, episode, *args, **kwargs)

    monkeypatch.setattr(runner, "run_episode", stopping)
    with pytest.raises(KeyboardInterrupt):
        main(_cfg(out, episodes=2, checkpoint_seconds=1e-6))
    monkeypatch.setattr(runner, "run_episode", real)
    assert len(_table(out)) == 1 and (out / "episodes.ckpt.pkl").exists() and (out / "mapping.toml").exists()
    main(_cfg(out, episodes=2, resume=True))
    assert _table(out) == _table(reference) and _table(out)[1]["source_rows"] > 0  # transfers, as it did
    assert (out / "mapping.toml").read_text() == (reference / "mapping.toml").read_text()
    with pytest.raises(ValueError, match="holds another run"):  # one searching after another number
        main(_cfg(out, episodes=3, mapping_episodes=2, resume=True))


def test_the_python_api_switches_once_and_pickles_on_either_side_of_it() -> None:
    spec = tasks.get_spec("mc2d-highpower")
    env = tasks.make(spec.id, seed=0)
    alone = make_agent("fitted-rmax", spec, 0, {"grid_points": 3})
    assert isinstance(alone, FittedRMaxAgent)
    agent = AutoMapping(alone, spec, from_dataset(SAMPLE), episodes=1)
    assert agent.params()["mapping"] == "auto" and "mapping_chosen" not in agent.params()
    before = pickle.loads(pickle.dumps(agent))  # a checkpoint before the switch
    run_episode(env, agent, 0, seed=0)
    assert agent.chosen is not None and agent.chosen.after == 1 and agent.params()["mapping_chosen"]
    assert tomllib.loads(agent.chosen.mapping)["target_task"] == "mc2d-highpower"
    source = alone.model.source
    assert source is not None
    after = pickle.loads(pickle.dumps(agent))  # a checkpoint after it: the chosen mapping, transferring
    run_episode(env, agent, 1)
    assert alone.model.source is source and agent.chosen.after == 1  # the switch happens once
    assert after.chosen == agent.chosen and after.agent.model.source is not None
    run_episode(tasks.make(spec.id, seed=0), before, 0, seed=0)
    assert before.chosen is not None and before.chosen.mapping == agent.chosen.mapping
    assert before.chosen.table["ranked"] == agent.chosen.table["ranked"]
