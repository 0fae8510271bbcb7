"""The body of `timbrel summarize`: results folders folded into one CSV row per transfer condition."""

from __future__ import annotations

import argparse

from pipeline.commands.errors import CliError


def cmd_summarize(args: argparse.Namespace) -> int:
    from pipeline.analysis.readings import summarize, write_summary

    root = (args.root or args.out.parent).resolve()
    for folder in args.folders:
        if not folder.is_dir():
            raise CliError(f"{folder}: no such results folder")
        if not folder.resolve().is_relative_to(root):
            raise CliError(f"{folder}: not under {root}; pass --root with a folder that holds it")
    header, rows = summarize([f.resolve() for f in args.folders], root)
    if not rows:
        raise CliError(f"{', '.join(map(str, args.folders))}: no transfer condition with finished trials")
    write_summary(rows, args.out, header)
    print(f"{args.out}: {len(rows)} rows from {len(args.folders)} folder(s)")
    return 0
