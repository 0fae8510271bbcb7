"""docs/tasks.md runs as written: its task file is written where its first line says, and every line
of its sh blocks runs through `timbrel`'s `main` in that folder. Its table names every built-in
family task. (Its python block shows a module of the reader's own and is not run.)"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from pipeline import tasks
from pipeline.cli import main
from pipeline.tasks import gymnasium_families

DOC = Path(__file__).resolve().parents[2] / "docs" / "tasks.md"
FENCE = re.compile(r"^```([\w-]*)[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def blocks(language: str) -> list[str]:
    return [body for lang, body in FENCE.findall(DOC.read_text(encoding="utf-8")) if lang == language]


def test_the_cartpole_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    for body in blocks("toml"):
        name = body.splitlines()[0].removeprefix("#").strip()
        Path(name).write_text(body)
    spec = tasks.load("cartpole-longer.toml")
    assert spec.attributes == (("length", 1.5),) and spec.family == "cartpole"
    assert spec.variables[0].high == tasks.SPECS["cartpole"].variables[0].high  # Gymnasium's bound
    lines = [shlex.split(line) for body in blocks("sh") for line in body.splitlines() if line.strip()]
    assert len(lines) >= 4
    for argv in lines:
        assert argv[0] == "timbrel"
        assert main([*argv[1:], *(["--quiet"] if argv[1] in ("record", "learn") else [])]) == 0, argv
    assert Path("cartpole-longer-sarsa/episodes.parquet").exists()


def test_the_table_names_every_family_task() -> None:
    text = DOC.read_text(encoding="utf-8")
    for task_id, spec in gymnasium_families.SPECS.items():
        assert f"| `{task_id}` | `{spec.gym_id}` |" in text
