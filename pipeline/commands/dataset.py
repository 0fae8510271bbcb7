"""The bodies of the dataset commands: `timbrel record`, `inspect`, `convert`, `verify`, `export`, `import`.

Each `cmd_NAME(args)` calls the store (or the recorder) with the parsed
arguments, prints what it did and returns the exit status; a damaged dataset
or a bad name is a `CliError`. The store is imported inside, so that
`timbrel --help` imports no pyarrow.
"""

from __future__ import annotations

import argparse
import sys

from pipeline.commands.errors import CliError
from pipeline.commands.options import show_progress


def cmd_record(args: argparse.Namespace) -> int:
    from pipeline.commands.record import RecordConfig, RecordInterrupted, record
    from pipeline.store.writer import Mode

    mode: Mode = "append" if args.append else "overwrite" if args.overwrite else "new"
    formats = ("parquet", "mcap") if args.format == "both" else (args.format,)
    cfg = RecordConfig(
        out=args.out,
        task=args.task,
        agent=args.agent,
        episodes=args.episodes,
        seed=args.seed,
        mode=mode,
        formats=formats,
        progress=show_progress(args),
        rerun=args.rerun,
    )
    try:
        m = record(cfg)
    except RecordInterrupted as exc:
        raise CliError(str(exc)) from None
    print(
        f"{args.out}: {m.episodes} episodes, {m.transitions} tuples, {m.goals} reached the goal "
        f"({', '.join(m.files)})"
    )
    if cfg.rerun is not None:
        print(f"wrote {cfg.rerun}; open it with `timbrel replay {cfg.rerun}`")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    import json

    from pipeline.store import open_dataset
    from pipeline.store.inspect import format_summary, plot_coverage, summarize

    ds = open_dataset(args.dir)
    summary = summarize(ds)
    print(json.dumps(summary.to_dict(), indent=2) if args.json else format_summary(summary))
    if args.plot:
        print(f"coverage plot: {plot_coverage(ds, args.plot)}", file=sys.stderr if args.json else sys.stdout)
    damaged = [status for status in summary.checksums.values() if status != "ok"]
    if damaged:
        raise CliError(damaged[0])  # the summary above came from an intact format
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from pipeline.store.verify import convert

    m = convert(args.dir, args.to)
    sizes = ", ".join(f"{name} {entry.bytes:,} bytes" for name, entry in m.files.items())
    print(f"{args.dir}: rebuilt {args.to} from the other format; files: {sizes}")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from pipeline.store.repair import repair
    from pipeline.store.verify import verify

    if args.repair:
        _, message = repair(args.dir)
        print(message)
    checks = verify(args.dir)
    for check in checks:
        print(f"{'ok' if check.ok else 'FAIL':<5} {check.what}")
    problems = [c.problem for c in checks if not c.ok]
    if problems:
        raise CliError(
            problems[0] + (f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else "")
        )
    return 0


# --- Minari interop (`timbrel export`, `timbrel import`; `learn --source minari:NAME`) -------------


def cmd_export(args: argparse.Namespace) -> int:
    from pipeline.store.minari.exporting import ExportConfig, export_minari

    cfg = ExportConfig(args.dir, args.name, args.root, args.overwrite, args.data_format)
    done = export_minari(cfg)
    print(
        f"{args.dir}: wrote Minari dataset {done.name} ({done.episodes} episodes, {done.steps} steps) "
        f"at {done.folder}; read it with minari.load_dataset({done.name!r})"
    )
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from pipeline.store.minari.exporting import PREFIX
    from pipeline.store.minari.importing import ImportConfig, import_minari

    if not args.source.startswith(PREFIX):
        raise CliError(
            f"{args.source!r}: name the Minari dataset as {PREFIX}NAME, e.g. {PREFIX}timbrel/random-mc2d-v0"
        )
    formats = ("parquet", "mcap") if args.format == "both" else (args.format,)
    cfg = ImportConfig(
        args.source.removeprefix(PREFIX), args.out, args.task, args.root, args.overwrite, formats
    )
    m, changes = import_minari(cfg)
    for change in changes:
        print(f"note: {change}", file=sys.stderr)
    print(f"{args.out}: {m.episodes} episodes, {m.transitions} tuples of task {m.task.id} from {args.source}")
    return 0
