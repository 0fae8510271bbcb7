"""Checks of the numbers a command's config holds, for callers that build one without the CLI."""

from __future__ import annotations

import math


def check_count(name: str, value: int | None, minimum: int, optional: bool = False) -> None:
    """`value` is a whole number >= `minimum` (or None, when `optional`), else a `ValueError`."""
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum}, got {value!r}")


def check_seconds(name: str, value: float) -> None:
    """`value` is a finite number of seconds >= 0, else a `ValueError`."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value!r}")
