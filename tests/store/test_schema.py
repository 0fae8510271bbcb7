"""`check_structure` finds the first row that breaks an episode rule, and nothing at episode boundaries."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.store.schema import DatasetError, TupleArrays, check_structure, empty_tuples

WHERE = Path("tuples.x")


def _tuples(n_episodes: int, length: int, n_dims: int, seed: int) -> TupleArrays:
    """Random tuples with the episode structure only (the content checks are `checks.py`'s)."""
    rng = np.random.default_rng(seed)
    n = n_episodes * length
    episode = np.repeat(np.arange(n_episodes, dtype=np.int32), length)
    states = rng.normal(size=(n + n_episodes, n_dims))
    rows = np.arange(n) + episode
    last = np.zeros(n, dtype=bool)
    last[length - 1 :: length] = True
    goal = last & (episode % 2 == 0)
    return TupleArrays(
        episode=episode,
        step=np.tile(np.arange(length, dtype=np.int32), n_episodes),
        state=states[rows],
        action=rng.integers(0, 5, n).astype(np.int8),
        reward=rng.normal(size=n),
        next_state=states[rows + 1],
        terminated=goal,
        truncated=last & ~goal,
    )


def _changed(t: TupleArrays, column: str, row: int, change: Callable[[np.ndarray], None]) -> TupleArrays:
    values = getattr(t, column).copy()
    change(values[row : row + 1])
    return replace(t, **{column: values})


def _set(value: object) -> Callable[[np.ndarray], None]:
    def change(a: np.ndarray) -> None:
        a[...] = value

    return change


@pytest.mark.parametrize(
    ("column", "row", "change", "message"),
    [
        ("step", 13, _set(99), "step does not count 0, 1, 2, ... within its episode at row 13 "),
        ("step", 20, _set(1), "step does not count 0, 1, 2, ... within its episode at row 20 "),
        (
            "truncated",
            7,
            _set(True),
            "terminated/truncated is set on a row that is not its episode's last at row 7 ",
        ),
        (
            "truncated",
            39,
            _set(False),
            "the episode's last row is neither terminated nor truncated (a flag is missing) at row 39",
        ),
        ("next_state", 25, _set(0.5), "next_state differs from the state of the next step at row 25 "),
        ("state", 26, _set(0.5), "next_state differs from the state of the next step at row 25 "),
        ("episode", 40, _set(5), "found episode 5 at row 40 where episode 2 was expected"),
    ],
    ids=[
        "step-jump",
        "first-step-not-0",
        "early-flag",
        "no-flag-at-end",
        "next-state",
        "state",
        "episode-ids",
    ],
)
def test_the_first_broken_row_is_named(
    column: str, row: int, change: Callable[[np.ndarray], None], message: str
) -> None:
    t = _tuples(3, 20, 2, seed=0)  # rows 0-19, 20-39, 40-59; episode 1 ends truncated
    assert not t.terminated[39] and t.truncated[39]
    with pytest.raises(DatasetError) as error:
        check_structure(_changed(t, column, row, change), WHERE)
    assert str(error.value).startswith(f"{WHERE}: ") and message in str(error.value), error.value


def test_bytes_not_just_values_must_chain() -> None:
    t = _tuples(2, 10, 3, seed=1)
    t = _changed(t, "next_state", 4, _set(0.0))
    t = _changed(t, "state", 5, _set(-0.0))  # equal as floats, different bytes
    with pytest.raises(DatasetError, match="next_state differs from the state of the next step at row 4 "):
        check_structure(t, WHERE)


def test_episode_boundaries_need_not_chain_and_the_index_is_right() -> None:
    t = _tuples(4, 15, 2, seed=2)
    assert not np.array_equal(t.next_state[14], t.state[15])  # a fresh start after each episode
    index = check_structure(t, WHERE)
    assert list(index.first_row) == [0, 15, 30, 45] and list(index.length) == [15] * 4
    assert list(index.goal) == [True, False, True, False]
    assert len(check_structure(empty_tuples(2), WHERE)) == 0
    assert list(check_structure(_tuples(3, 1, 2, seed=3), WHERE).length) == [1, 1, 1]  # one-step episodes
