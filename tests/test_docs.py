"""The docs' result tables are the generated reports' own rows: a number in docs/ cannot drift from its data.

Wherever a doc links a results folder's `report.md`, every table row of that
section (up to the next heading) must be a row of the report, or the report's
row with some columns left out (the cells kept in order).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
REPORT_LINK = re.compile(r"\]\(((?:\.\./)?datasets/results/[^)]*report\.md)\)")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table_rows(text: str) -> list[list[str]]:
    rows = [_cells(line) for line in text.splitlines() if line.startswith("|")]
    return [r for r in rows if not all(set(c) <= set("-: ") for c in r)]


def _subsequence(short: list[str], long: list[str]) -> bool:
    it = iter(long)
    return all(any(c == x for x in it) for c in short)


def sections(doc: Path) -> list[tuple[Path, list[list[str]]]]:
    """(report, the section's table rows) for every section of `doc` that links a report."""
    out = []
    for section in re.split(r"^#{2,4} ", doc.read_text(encoding="utf-8"), flags=re.MULTILINE):
        for link in REPORT_LINK.findall(section):
            out.append(((doc.parent / link).resolve(), _table_rows(section)))
    return out


CITED = [(doc, report, rows) for doc in DOCS for report, rows in sections(doc)]


def test_the_docs_cite_reports() -> None:
    assert len(CITED) >= 4  # the four figures at least


@pytest.mark.parametrize(
    ("doc", "report", "rows"), CITED, ids=[f"{d.name}:{r.parent.name}" for d, r, _ in CITED]
)
def test_cited_tables_are_the_reports_rows(doc: Path, report: Path, rows: list[list[str]]) -> None:
    assert report.exists(), f"{doc.name} links {report}, which does not exist"
    generated = _table_rows(report.read_text(encoding="utf-8"))
    stray = [" | ".join(r) for r in rows if not any(_subsequence(r, g) for g in generated)]
    assert not stray, f"{doc.name}: rows not in {report.relative_to(ROOT)}:\n" + "\n".join(stray)


def test_performance_page_names_no_commit() -> None:
    """docs/performance.md is a reader's page: figures with the command that measures them, no history."""
    text = (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")
    commits = re.findall(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b", text)
    assert not commits, f"docs/performance.md names commits {commits}: say what is measured, and how"
