"""What the command bodies read off the parsed arguments beyond plain values: progress, `--set` pairs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pipeline.commands.errors import CliError


def show_progress(args: argparse.Namespace) -> bool:
    """The one place that decides on progress bars: on a terminal only, and never with --quiet."""
    return not args.quiet and sys.stderr.isatty()


def parse_options(pairs: Sequence[str]) -> dict[str, str]:
    """`--set NAME=VALUE ...` as a dict of Fitted R-MAX config fields (values still text)."""
    options: dict[str, str] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise CliError(f"--set expects NAME=VALUE (a Fitted R-MAX config field), got {pair!r}")
        options[name] = value
    return options
