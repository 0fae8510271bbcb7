"""The crash matrix (`crash_matrix.py`): small in every test run, large on demand.

pytest -m crash_matrix_large tests/store/test_crash_matrix.py -s   # prints docs/datasets.md's table
"""

from __future__ import annotations

from pathlib import Path

import pytest

from .crash_matrix import COMMANDS, LARGE, SMALL, run_matrix, table

LARGE_MARK = "crash_matrix_large"


def test_no_kill_of_any_writing_command_loses_a_finished_episode(tmp_path: Path) -> None:
    results = run_matrix(tmp_path, SMALL)
    print(table(results))
    assert [r.command for r in results] == [c.name for c in COMMANDS]
    assert all(r.points for r in results)
    assert sum(r.lost for r in results) == 0, table(results)


@pytest.mark.crash_matrix_large
def test_the_large_crash_matrix(tmp_path: Path, request: pytest.FixtureRequest) -> None:
    if LARGE_MARK not in (request.config.getoption("markexpr") or ""):
        pytest.skip(f"on demand: pytest -m {LARGE_MARK} {__file__}")
    results = run_matrix(tmp_path, LARGE)
    print(table(results))
    assert sum(r.lost for r in results) == 0, table(results)
