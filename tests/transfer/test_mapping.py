"""Mapping files: the built-in Table 1, and every validation error naming the file and the entry."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.tasks import SPECS, get_spec
from pipeline.transfer import builtin_pairs, find_mapping, load_mapping

MC2D, MC3D = get_spec("mc2d-standard"), get_spec("mc3d")

GOOD = """
source_task = "mc2d-standard"
target_task = "mc3d"

[actions]
neutral = "neutral"
north = "right"
east = "right"
south = "left"
west = "left"

[[state_alternatives]]
x = "x"
x_dot = "x_dot"

[[state_alternatives]]
y = "x"
y_dot = "x_dot"
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "pair.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("source_id", ["mc2d-standard", "mc2d-nogoal", "mc2d-highpower"])
def test_builtin_mapping_is_table_1(source_id: str) -> None:
    mapping = find_mapping(SPECS[source_id], MC3D)
    assert dict(mapping.action_pairs) == {
        "neutral": "neutral",
        "north": "right",
        "east": "right",
        "south": "left",
        "west": "left",
    }
    assert [alt.pairs for alt in mapping.alternatives] == [
        (("x", "x"), ("x_dot", "x_dot")),
        (("y", "x"), ("y_dot", "x_dot")),
    ]
    # Resolved to columns of mc3d's (x, x_dot, y, y_dot) and mc2d's (x, x_dot).
    assert mapping.alternatives[1].target_columns.tolist() == [2, 3]
    assert mapping.alternatives[1].source_columns.tolist() == [0, 1]
    assert mapping.source_action(MC3D.action_index("north")) == SPECS[source_id].action_index("right")
    assert mapping.target_actions_of(SPECS[source_id].action_index("left")) == ("west", "south")
    assert f"{source_id}_to_mc3d" in builtin_pairs()


def test_user_file_equals_builtin(tmp_path: Path) -> None:
    mine = find_mapping(MC2D, MC3D, write(tmp_path, GOOD))
    builtin = find_mapping(MC2D, MC3D)
    assert mine.action_pairs == builtin.action_pairs
    assert [a.pairs for a in mine.alternatives] == [a.pairs for a in builtin.alternatives]
    assert mine.origin.endswith("pair.toml")


def test_no_builtin_for_the_pair() -> None:
    with pytest.raises(ValueError, match=r"no built-in mapping from task 'mc3d' to task 'mc2d-standard'"):
        find_mapping(MC3D, MC2D)


BAD = [
    # (replace this, with this, message must contain)
    (
        'east = "right"',
        'east = "rihgt"',
        r"\[actions\] east = 'rihgt': source task 'mc2d-standard' has no action",
    ),
    ('east = "right"', 'eats = "right"', r"\[actions\] eats: target task 'mc3d' has no action 'eats'"),
    ('west = "left"\n', "", r"target action\(s\) west have no source action"),
    ('y_dot = "x_dot"', 'y_dit = "x_dot"', r"#2 y_dit: target task 'mc3d' has no state variable"),
    ('y_dot = "x_dot"', 'y_dot = "v"', r"#2 y_dot = 'v': source task 'mc2d-standard' has no state variable"),
    ('y_dot = "x_dot"', 'y_dot = "x"', r"#2 maps both y and y_dot onto source variable 'x'"),
    ('x = "x"\nx_dot = "x_dot"', 'x = "x_dot"\nx_dot = "x"', r"#1 x = 'x_dot': ranges differ"),
    (
        'source_task = "mc2d-standard"',
        'source_task = "mc2d-highpower"',
        r"source_task = 'mc2d-highpower', but",
    ),
    (
        'target_task = "mc3d"',
        'target_task = "mc3d-hard"',
        r"target_task = 'mc3d-hard', but the target is task",
    ),
    ('target_task = "mc3d"', "", r"missing target_task"),
    ('target_task = "mc3d"', 'target_task = "mc3d"\nsorce = 1', r"unknown key\(s\) sorce"),
    ('east = "right"', "east = 2", r"\[actions\] east = 2: the value must be a name in quotes"),
    ('y = "x"\ny_dot = "x_dot"', 'x = "x"\nx_dot = "x_dot"', r"#2 repeats #1"),
    ("[[state_alternatives]]", "[[state_alternativs]]", r"unknown key"),
    ("[actions]", "[actions", r"not valid TOML"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_bad_mapping_names_file_and_entry(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ValueError, match=message) as info:
        load_mapping(path, MC2D, MC3D)
    assert str(info.value).startswith(f"mapping {path}")
    assert "\n" not in str(info.value)


def test_mapping_for_other_dataset_task(tmp_path: Path) -> None:
    """A mapping written for the standard source, given a high-power dataset."""
    with pytest.raises(ValueError, match=r"but the source dataset is task 'mc2d-highpower'"):
        load_mapping(write(tmp_path, GOOD), SPECS["mc2d-highpower"], MC3D)


def test_no_alternatives(tmp_path: Path) -> None:
    text = GOOD.split("[[state_alternatives]]")[0]
    with pytest.raises(ValueError, match=r"needs at least one \[\[state_alternatives\]\]"):
        load_mapping(write(tmp_path, text), MC2D, MC3D)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.toml: no such file"):
        load_mapping(tmp_path / "nope.toml", MC2D, MC3D)
