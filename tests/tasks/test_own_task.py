"""Issue #33's Done-when: a task of one's own, brought by task files only.

The test writes a small environment into a module of its own (a point that rolls along a line), a
task file for it and one for a variant (a stronger push, set as an attribute), and a mapping file
between them; then record -> verify -> learn --source -> replay --summary run through `timbrel`'s
`main` with no other code.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline import tasks
from pipeline.cli import main

ENV = '''
import gymnasium as gym
import numpy as np
from gymnasium import spaces


class Line(gym.Env):
    """A point on [0, 1] with a velocity: push left, not, or right; the goal is x >= 0.9."""

    def __init__(self):
        self.push = 0.05
        self.observation_space = spaces.Box(
            np.array([0.0, -np.inf]), np.array([1.0, np.inf]), dtype=np.float64
        )  # the velocity is unbounded here: the task file gives its range
        self.action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = np.array([self.np_random.uniform(0.0, 0.3), 0.0])
        return self.state.copy(), {}

    def step(self, action):
        x, v = self.state
        v = min(max(v + self.push * (int(action) - 1), -0.2), 0.2)
        x = min(max(x + v, 0.0), 1.0)
        self.state = np.array([x, 0.0 if x == 0.0 else v])
        return self.state.copy(), -1.0, bool(x >= 0.9), False, {}


gym.register("Line-v0", entry_point=__name__ + ":Line", max_episode_steps=40)
'''

TASK = """
id = "{id}"
env = "timbrel_own_line:Line-v0"
description = "a point rolling on a line"
actions = ["left", "none", "right"]
{attributes}
[reward]
low = -1.0
high = -1.0

[[variables]]
name = "x"
unit = "position"

[[variables]]
name = "v"
low = -0.2
high = 0.2
unit = "position/step"
"""

MAPPING = """
source_task = "line"
target_task = "line-strong"

[actions]
left = "left"
none = "none"
right = "right"

[[state_alternatives]]
x = "x"
v = "v"
"""


@pytest.fixture
def files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    (tmp_path / "timbrel_own_line.py").write_text(ENV)
    monkeypatch.syspath_prepend(str(tmp_path))
    written = {
        "line": TASK.format(id="line", attributes=""),
        "strong": TASK.format(id="line-strong", attributes="[attributes]\npush = 0.1"),
        "mapping": MAPPING,
    }
    out = {}
    for name, text in written.items():
        out[name] = tmp_path / f"{name}.toml"
        out[name].write_text(textwrap.dedent(text))
    return out


def test_record_verify_learn_with_source(files: dict[str, Path], tmp_path: Path) -> None:
    source, run, target = (tmp_path / n for n in ("source", "run", "target"))
    assert main(["tasks", str(files["strong"])]) == 0
    quiet = "--quiet"
    assert main(["record", "--task", str(files["line"]), "--episodes", "2", "--out", str(source), quiet]) == 0
    files["line"].unlink()  # the dataset carries its task: it verifies and serves without the file
    assert main(["verify", str(source)]) == 0
    assert main([
        "learn", "--task", str(files["strong"]), "--episodes", "2", "--source", str(source),
        "--mapping", str(files["mapping"]), "--set", "grid_points=3", "--out", str(run),
        "--record", str(target), quiet,
    ]) == 0  # fmt: skip
    assert main(["verify", str(target)]) == 0

    rows = pq.read_table(run / "episodes.parquet").to_pylist()
    assert [r["episode"] for r in rows] == [0, 1]
    assert all(0 < r["steps"] <= 40 and r["return"] == -r["steps"] for r in rows)
    assert rows[0]["source_instances"] > 0  # the source's instances reached the target's model
    spec = tasks.TaskSpec.from_json((run / "task.json").read_text())
    assert spec == tasks.load(files["strong"])
    assert spec.attributes == (("push", 0.1),) and spec.variables[1].high == 0.2
    manifest = json.loads((source / "manifest.json").read_text())
    assert manifest["task"]["gym_id"] == "timbrel_own_line:Line-v0"


def test_replay_summary(files: dict[str, Path], tmp_path: Path) -> None:
    dataset, rrd = tmp_path / "dataset", tmp_path / "line.rrd"
    assert (
        main(["record", "--task", str(files["strong"]), "--episodes", "1", "--out", str(dataset), "--quiet"])
        == 0
    )
    assert main(["replay", str(dataset), "--out", str(rrd), "--quiet"]) == 0
    assert main(["replay", str(rrd), "--summary"]) == 0


def test_the_variant_moves_by_its_attribute(files: dict[str, Path]) -> None:
    def first_velocity(path: Path) -> float:
        env = tasks.make(str(path), seed=0)
        env.reset()
        return float(env.step(2)[0][1])

    assert first_velocity(files["line"]) == pytest.approx(0.05)
    assert first_velocity(files["strong"]) == pytest.approx(0.1)
