"""What every command checks of a path before it opens it, and of a text before it parses it.

A FIFO or a device opened for reading or writing blocks or never ends, and a
parser fed brackets nested deep enough raises `RecursionError`: both are
refused here, up front, with a line that names the path and says what it is.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any

MAX_NESTING = 64
"""Deepest bracket nesting a manifest, task or mapping file may have (ours nest 4 deep)."""

_BRACKETS = re.compile(r"[\[\]{}]")
_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def kind(path: Path) -> str:
    """What `path` is, as a message says it: 'a file', 'a folder', 'a FIFO (named pipe)', ..., 'missing'."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "missing"
    except NotADirectoryError:
        return "missing (a part of the path is a file, not a folder)"
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    if stat.S_ISREG(mode):
        return "a file"
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def special_kind(path: Path) -> str:
    """'' for a regular file, a folder or a missing path; else what it is (a FIFO, a device, a socket)."""
    what = kind(path)
    return "" if what in ("a file", "a folder") or what.startswith("missing") else what


def file_problem(path: Path) -> str:
    """'' for a regular file; else 'missing', or what it is instead ('a folder, not a regular file')."""
    found = kind(path)
    if found == "a file":
        return ""
    return found if found.startswith("missing") else f"{found}, not a regular file"


def require_file(path: Path, what: str, fix: str) -> Path:
    """`path` if it is a regular file, else a `ValueError` naming it, saying what it is and `fix`."""
    found = kind(path)
    if found != "a file":
        raise ValueError(f"{path}: {found}, not a {what} file; {fix}")
    return path


def nesting_problem(text: str, limit: int = MAX_NESTING) -> str:
    """'' if no bracket ([ or {) in `text` nests deeper than `limit`, else what is wrong.

    Brackets inside strings count too: an over-estimate that refuses only texts no timbrel file is like.
    """
    depth = deepest = 0
    for char in _BRACKETS.findall(text):  # a manifest of 10,000 episodes holds a dozen brackets
        if char in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > limit:
                    return f"brackets nest more than {limit} deep"
        elif char in "]}":
            depth = max(depth - 1, 0)
    return ""


def loads_json(text: str, where: object) -> Any:
    """`json.loads(text)`, refusing nesting deeper than `MAX_NESTING` first (a `ValueError` naming `where`,
    as `json.JSONDecodeError` is one), where the parser would raise `RecursionError`."""
    deep = nesting_problem(text)
    if deep:
        raise ValueError(f"{where}: {deep}, deeper than any timbrel file")
    return json.loads(text)
