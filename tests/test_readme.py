"""README.md's snippets run as written: every ```python and ```sh block, each in a fresh working folder.

A python block runs as `python -c BLOCK`; a sh block runs line by line, with `timbrel` being this
interpreter's `-m pipeline.cli` and `make ...` lines (the two commands that build a venv) skipped.
```text blocks are printed output and are not run. Each block must succeed on its own.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import TIMBREL

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FENCE = re.compile(r"^```([\w-]*)[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
RUN = ("python", "sh")
"""Languages of the blocks the test runs; any other fence (text, toml, ...) is shown, not run."""


def readme_blocks() -> list[tuple[str, int, str]]:
    """(language, line number, body) of every fenced block of README.md, in order."""
    text = README.read_text(encoding="utf-8")
    return [(m[1], text.count("\n", 0, m.start()) + 1, m[2]) for m in FENCE.finditer(text)]


def commands(block: str) -> list[list[str]]:
    """The argument lists of a sh block: comments dropped, `\\` continuations joined, `make` lines skipped."""
    joined = re.sub(r"\\\n", " ", block)
    lines = [shlex.split(line, comments=True) for line in joined.splitlines()]
    return [argv for argv in lines if argv and argv[0] != "make"]


def environment() -> dict[str, str]:
    """This process's environment with the checkout first on the path, so `pipeline` imports from it."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def run(argv: list[str], cwd: Path, where: str) -> None:
    done = subprocess.run(argv, cwd=cwd, env=environment(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, (
        f"{where}: {shlex.join(argv)} exited {done.returncode}\n{done.stderr[-3000:]}"
    )


BLOCKS = [(lang, line, body) for lang, line, body in readme_blocks() if lang in RUN]


def test_readme_has_runnable_blocks_of_both_kinds() -> None:
    """The README shows the CLI and the API (a parser that lost the blocks would pass everything below)."""
    assert {lang for lang, _, _ in BLOCKS} == set(RUN)
    unlabelled = [line for lang, line, _ in readme_blocks() if not lang]
    assert not unlabelled, f"README.md blocks without a language at lines {unlabelled}: label output ```text"


def test_sh_blocks_call_only_timbrel_and_make() -> None:
    """Every runnable line is a `timbrel` command (or `make`), so the test runs what a user would type."""
    for lang, line, body in BLOCKS:
        if lang == "sh":
            others = [argv[0] for argv in commands(body) if argv[0] != "timbrel"]
            assert not others, f"README.md line {line}: sh block runs {others}; only timbrel and make"


@pytest.mark.parametrize(
    ("lang", "line", "body"), BLOCKS, ids=[f"{lang}-line{line}" for lang, line, _ in BLOCKS]
)
def test_readme_block_runs(lang: str, line: int, body: str, tmp_path: Path) -> None:
    where = f"README.md line {line}"
    if lang == "python":
        run([sys.executable, "-c", body], tmp_path, where)
        return
    for argv in commands(body):
        run([*TIMBREL, *argv[1:]] if argv[0] == "timbrel" else argv, tmp_path, where)


PENDING: set[str] = set()
"""Docs the README links that are being written on other branches; empty this once they are merged."""


def test_readme_links_resolve() -> None:
    """Every relative link of README.md names a file or folder of the checkout."""
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text(encoding="utf-8"))
    local = [link for link in links if "://" not in link]
    missing = {link for link in local if not (ROOT / link).exists()} - PENDING
    assert local and not missing, f"README.md links to missing files: {sorted(missing)}"


def test_readme_is_for_users() -> None:
    """At most 300 lines, the data-flow picture near the top, results as a paragraph and a link."""
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300, "README.md is over 300 lines: move detail into docs/"
    assert text.find("docs/dataflow.png") < text.find("## The two commands")
    results = text.split("## Results", 1)[1].split("\n## ", 1)[0]
    tables = [line for line in results.splitlines() if line.startswith("|")]
    assert "docs/reproduction.md" in results and not tables, "results: a paragraph and a link"
