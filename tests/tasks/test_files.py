"""Task files: `tasks.load`, `tasks.from_gymnasium`, `timbrel tasks FILE.toml`, `--task FILE.toml`; every
bad file is one line naming the file and the key."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from pipeline import tasks
from pipeline.cli import build_parser, main
from pipeline.tasks import TaskSpec, Variable

ISSUE_EXAMPLE = """
id = "cartpole-long"
env = "CartPole-v1"
description = "CartPole with a pole twice as long"
max_episode_steps = 500
discount = 0.99
success = "truncated"
actions = ["left", "right"]
[make]
[attributes]
length = 1.0
[reward]
low = 1.0
high = 1.0
[[variables]]
name = "x"
unit = "m"
[[variables]]
name = "x_dot"
low = -5.0
high = 5.0
unit = "m/s"
[[variables]]
name = "theta"
unit = "rad"
[[variables]]
name = "theta_dot"
low = -5
high = 5
unit = "rad/s"
"""


def _file(tmp_path: Path, text: str, name: str = "task.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_issues_example_is_the_builtin_cartpole_long(tmp_path: Path) -> None:
    spec = tasks.load(_file(tmp_path, ISSUE_EXAMPLE))
    assert spec == tasks.SPECS["cartpole-long"]
    assert tasks.get_spec(str(tmp_path / "task.toml")) == spec  # what every --task resolves through


def test_a_file_on_a_family_environment_takes_the_familys_defaults(tmp_path: Path) -> None:
    text = 'id = "cartpole-heavy"\nenv = "CartPole-v1"\n[attributes]\nmasspole = 0.5\n'
    spec = tasks.load(_file(tmp_path, text))
    plain = tasks.SPECS["cartpole"]
    assert (spec.variables, spec.actions, spec.discount, spec.success) == (
        plain.variables, plain.actions, plain.discount, plain.success,
    )  # fmt: skip
    assert spec.family == "cartpole" and spec.attributes == (("masspole", 0.5),)
    env: Any = tasks.make(spec).unwrapped
    assert env.polemass_length == pytest.approx(0.25)  # recomputed by the family
    assert TaskSpec.from_json(spec.to_json()) == spec  # datasets store it as JSON


def test_from_gymnasium_reads_the_spaces() -> None:
    spec = tasks.from_gymnasium("Acrobot-v1", id="my-acrobot", reward=(-1, 0))
    assert spec.id == "my-acrobot" and spec.n_dims == 6 and spec.n_actions == 3
    assert spec.variable_names == tasks.SPECS["acrobot"].variable_names  # the family's names by default
    with pytest.raises(ValueError, match=r"variables: CartPole-v1's observation component 1 is unbounded"):
        tasks.from_gymnasium("CartPole-v1", reward=(1, 1), make={"sutton_barto_reward": True})
    with pytest.raises(ValueError, match=r"env: .*action space is Box.*Discrete\(n\) actions"):
        tasks.from_gymnasium("MountainCarContinuous-v0")


def test_from_gymnasium_takes_variables_by_name_range_or_table() -> None:
    spec = tasks.from_gymnasium(
        "CartPole-v1", id="cp", variables=[
            "x", Variable("x_dot", -3, 3), "theta", {"name": "theta_dot", "low": -4, "high": 4},
        ],
    )  # fmt: skip
    assert spec.variables[1] == Variable("x_dot", -3.0, 3.0) and spec.variables[3].high == 4.0
    with pytest.raises(ValueError, match=r"\[\[variables\]\] #2: variable x_dot: .*give low and high"):
        tasks.from_gymnasium("CartPole-v1", id="cp", variables=["x", "x_dot", "theta", "theta_dot"])


BAD = [
    ("id = 3\nenv = 'CartPole-v1'", "id: is 3, not a string"),
    ("env = 'CartPole-v1'", "id: missing"),
    ("id = 'a b'\nenv = 'CartPole-v1'", "id: 'a b': use letters, digits and '-'"),
    ("id = 'x'", "env: missing"),
    ("id = 'x'\nenv = 'NoSuchEnv-v9'", "env: gymnasium.make('NoSuchEnv-v9') failed"),
    ("id = 'x'\nenv = 'no_such_module_xyz:Env-v0'", "env: gymnasium.make"),
    ("id = 'x'\nenv = 'CartPole-v1'\ncolour = 1", "colour: unknown key"),
    ("id = 'x'\nenv = 'CartPole-v1'\ndiscount = 1.5", "discount 1.5, not in (0, 1]"),
    ("id = 'x'\nenv = 'CartPole-v1'\ndiscount = 'high'", "discount: is 'high', not a finite number"),
    ("id = 'x'\nenv = 'CartPole-v1'\nsuccess = 'won'", "success: is 'won'"),
    ("id = 'x'\nenv = 'CartPole-v1'\nmax_episode_steps = 0", "max_episode_steps: is 0"),
    ("id = 'x'\nenv = 'CartPole-v1'\nactions = ['l']", "actions: CartPole-v1 has 2 actions"),
    ("id = 'x'\nenv = 'CartPole-v1'\n[reward]\nlow = 1", "reward: must be a table of low and high"),
    ("id = 'x'\nenv = 'CartPole-v1'\n[reward]\nlow = 1\nhigh = 0", "reward range [1.0, 0.0]"),
    ("id = 'x'\nenv = 'CartPole-v1'\n[attributes]\nlength = [1, 2]", "attributes.length: is [1, 2]"),
    ("id = 'x'\nenv = 'CartPole-v1'\n[make]\nrender_mode = {a = 1}", "make.render_mode: is {'a': 1}"),
    (
        "id = 'x'\nenv = 'CartPole-v1'\n[[variables]]\nname = 'x'",
        "variables: CartPole-v1 observes 4 components",
    ),
    (
        "id = 'x'\nenv = 'CartPole-v1'\n"
        + "[[variables]]\nname = 'a'\nlow = 0\nhigh = 1\n" * 2
        + "[[variables]]\nnme = 'x'\n" * 2,
        "[[variables]] #3.nme: unknown key",
    ),
    (
        "id = 'x'\nenv = 'CartPole-v1'\n" + "[[variables]]\nname = 'a'\nlow = 0\nhigh = 1\n" * 4,
        "distinct names",
    ),
    ("id = 'cartpole'\nenv = 'CartPole-v1'\ndiscount = 1.0", "id: cartpole is a built-in task"),
    ("id = 'x'\nenv = 'CartPole-v1'\n[[variables", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[m for _, m in BAD])
def test_a_bad_task_file_is_one_line_naming_the_file_and_key(
    tmp_path: Path, text: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _file(tmp_path, text, "bad.toml")
    with pytest.raises(ValueError) as caught:
        tasks.load(path)
    line = str(caught.value)
    assert line.startswith(f"task file {path}: ") and message in line and "\n" not in line
    assert main(["tasks", str(path)]) == 2
    assert capsys.readouterr().err.strip() == f"timbrel tasks: error: {line}"


def test_a_missing_task_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["learn", "--task", str(tmp_path / "none.toml"), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert "none.toml: missing, not a TOML task file" in err and "\n" not in err


def test_every_task_option_takes_a_task_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = str(_file(tmp_path, ISSUE_EXAMPLE))
    parser = build_parser()
    for argv, dest in [
        (["record", "--task", path, "--out", "d"], "task"),
        (["learn", "--task", path, "--out", "d"], "task"),
        (["import", "minari:x/y-v0", "--task", path, "--out", "d"], "task"),
        (["mapping", "search", "d", "--target", path], "target"),
    ]:
        assert getattr(parser.parse_args(argv), dest) == path
    assert main(["record", "--task", "cartpole-longer", "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "unknown task 'cartpole-longer'" in err and "FILE.toml" in err and err.count("\n") == 1
