"""The `timbrel` command: it parses arguments and calls the pipeline, nothing more."""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import sys
from collections.abc import Sequence

from pipeline.cli import args as cli_args
from pipeline.cli import store_args as cli_store_args
from pipeline.cli.errors import (
    INTERRUPTED,
    TERMINATED,
    CliError,
    Terminated,
    error_line,
    sigterm_as_interrupt,
)


def cmd_tasks(args: argparse.Namespace) -> int:
    from pipeline.tasks import SPECS

    print(f"{'task':<16} {'gymnasium id':<36} {'force':>7} {'goal':<18} {'variables':<36} actions")
    for spec in SPECS.values():
        goal = " and ".join(f"{n}>={t}" for n, t in spec.goal) if spec.goal else "none"
        variables = ", ".join(f"{v.name}[{v.low:g},{v.high:g}]" for v in spec.variables)
        print(
            f"{spec.id:<16} {spec.gym_id:<36} {spec.force:>7g} {goal:<18} {variables:<36} "
            f"{', '.join(spec.action_names)}"
        )
    print(
        "\nAll tasks: reward -1 per step, at most 500 steps, gravity 0.0025*cos(3p) "
        "(the paper's 0.025 is an erratum), start x=-pi/6 (and y=-pi/6) at rest, "
        "positions perturbed by U[-0.005, 0.005] once per trial."
    )
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from pipeline.commands.demo import DemoConfig, main

    cfg = DemoConfig(
        out=args.out,
        source_episodes=args.source_episodes,
        target_episodes=args.target_episodes,
        seeds=tuple(range(args.seed, args.seed + args.trials)),
        rerun=not args.no_rerun,
        progress=cli_args.show_progress(args),
        options=_parse_options(args.set),
    )
    main(cfg)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from pipeline.bench.table import BenchConfig, main

    cfg = BenchConfig(quick=args.quick, seed=args.seed, progress=cli_args.show_progress(args), full=args.full)
    main(list(args.names), cfg)
    return 0


def _parse_options(pairs: Sequence[str]) -> dict[str, str]:
    options: dict[str, str] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise CliError(f"--set expects NAME=VALUE (a Fitted R-MAX config field), got {pair!r}")
        options[name] = value
    return options


def cmd_learn(args: argparse.Namespace) -> int:
    from pipeline.commands.learn import LearnConfig, main, main_trials

    options: dict[str, str] = _parse_options(args.set)
    if args.preset:
        options["preset"] = args.preset
    cfg = LearnConfig(
        task=args.task,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        agent=args.agent,
        options=options,
        progress=cli_args.show_progress(args),
        record=args.record,
        source=args.source,
        mapping=args.mapping,
        merge=args.merge,
        rerun=args.rerun,
        overwrite=args.overwrite,
        resume=args.resume,
        checkpoint_seconds=args.checkpoint_seconds,
    )
    if args.trials is not None:
        summary = main_trials(cfg, args.trials)
        for key, value in summary.items():
            print(f"{key:<42} {value}")
        print(f"wrote {cfg.out}/seed-*/ and {cfg.out}/summary.json")
        return 0
    results = main(cfg)
    goals = [r.episode + 1 for r in results if r.goal]
    first = f"first goal in episode {goals[0]}" if goals else "goal never reached"
    print(f"{len(results)} episodes, {sum(r.steps for r in results)} steps, {len(goals)} goals, {first}")
    print(f"wrote {cfg.out}/episodes.parquet, config.json, task.json, curve.png")
    if cfg.rerun is not None:
        print(f"wrote {cfg.rerun}; open it with `timbrel replay {cfg.rerun}`")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    path = args.path
    if path.is_dir():
        if args.out is None:
            raise CliError(
                f"{path} is a dataset folder: say where to write the recording with --out FILE.rrd"
            )
        from replay.dataset import dataset_to_recording

        episodes, steps = dataset_to_recording(path, args.out, progress=cli_args.show_progress(args))
        print(
            f"wrote {args.out}: {episodes} episodes, {steps} steps; open it with `timbrel replay {args.out}`"
        )
        return 0
    if args.out is not None:
        raise CliError(f"--out turns a dataset folder into a recording, but {path} is not a folder")
    from replay import viewer

    if args.summary:
        print(viewer.format_summary(path, viewer.read_summary(path)))
        return 0
    return viewer.open_viewer(path, web=args.web, port=args.port)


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
        progress=cli_args.show_progress(args),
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


def cmd_experiment(args: argparse.Namespace) -> int:
    from pipeline.commands.experiment import ExperimentConfig, main
    from pipeline.experiments.backends import BackendConfig

    backend = BackendConfig(backend=args.backend, workers=args.workers, address=args.address)
    if args.address and args.backend != "ray":
        raise CliError("--address needs --backend ray")
    cfg = ExperimentConfig(
        name=args.name, trials=args.trials, episodes=args.episodes, out=args.out, seed=args.seed,
        backend=backend, checkpoint_seconds=args.checkpoint_seconds, only=tuple(args.only or ()),
        rmax_options=_parse_options(args.set), index_options={"merge": args.merge} if args.merge else {},
        progress=cli_args.show_progress(args),
    )  # fmt: skip
    main(cfg)
    return 0


def cmd_summarize(args: argparse.Namespace) -> int:
    from pipeline.analysis.readings import summarize, write_summary

    root = (args.root or args.out.parent).resolve()
    for folder in args.folders:
        if not folder.is_dir():
            raise CliError(f"{folder}: no such results folder")
        if not folder.resolve().is_relative_to(root):
            raise CliError(f"{folder}: not under {root}; pass --root with a folder that holds it")
    rows = summarize([f.resolve() for f in args.folders], root)
    if not rows:
        raise CliError(f"{', '.join(map(str, args.folders))}: no transfer condition with finished trials")
    write_summary(rows, args.out)
    print(f"{args.out}: {len(rows)} rows from {len(args.folders)} folder(s)")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from pipeline.experiments.reproduce import reproduce

    differ = 0
    for marker in args.markers:
        done = reproduce(marker, args.episodes)
        verdict = "identical" if done.difference is None else f"DIFFERS: {done.difference}"
        print(f"{marker}: {done.episodes} episodes, {len(done.columns)} columns: {verdict}")
        differ += done.difference is not None
    return 1 if differ else 0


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


def build_parser() -> argparse.ArgumentParser:
    parser, sub = cli_args.new_parser()
    handlers = {
        cli_args.add_tasks: cmd_tasks,
        cli_args.add_demo: cmd_demo,
        cli_args.add_bench: cmd_bench,
        cli_args.add_learn: cmd_learn,
        cli_args.add_replay: cmd_replay,
        cli_store_args.add_record: cmd_record,
        cli_store_args.add_inspect: cmd_inspect,
        cli_store_args.add_convert: cmd_convert,
        cli_store_args.add_verify: cmd_verify,
        cli_args.add_experiment: cmd_experiment,
        cli_args.add_summarize: cmd_summarize,
        cli_args.add_reproduce: cmd_reproduce,
        cli_store_args.add_export: cmd_export,
        cli_store_args.add_import: cmd_import,
    }
    for add, handler in handlers.items():
        add(sub).set_defaults(func=handler)
    return parser


def _stacks_on_sigusr1() -> None:
    """`kill -USR1 PID` prints every thread's stack to stderr: for a run that seems to hang."""
    if not hasattr(signal, "SIGUSR1"):
        return
    with contextlib.suppress(OSError, ValueError):  # stderr is no real file (main() called in-process)
        faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit status (2: a one-line error; a bug keeps its traceback)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a usage error (one line, already printed), --help or --version
        return exc.code if isinstance(exc.code, int) else 2
    _stacks_on_sigusr1()
    try:
        with sigterm_as_interrupt():
            return int(args.func(args))
    except BrokenPipeError:
        # Output piped into `head` and the like: stop quietly, as Unix tools do.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (CliError, ValueError, OSError) as exc:  # a user's mistake or the machine's state
        print(f"timbrel {args.command}: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (`Terminated`)
        print(f"timbrel {args.command}: {error_line(exc) if str(exc) else 'interrupted'}", file=sys.stderr)
        return TERMINATED if isinstance(exc, Terminated) else INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
