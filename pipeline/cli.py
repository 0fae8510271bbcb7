"""The `timbrel` command: it parses arguments and calls the pipeline, nothing more."""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import sys
from collections.abc import Sequence

from pipeline import cli_args


class CliError(Exception):
    """An error to show the user as one line, with a non-zero exit."""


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
    from pathlib import Path

    from pipeline.experiments.demo import DemoConfig, main

    cfg = DemoConfig(
        out=Path(args.out),
        source_episodes=args.source_episodes,
        target_episodes=args.target_episodes,
        seeds=tuple(range(args.seed, args.seed + args.trials)),
        rerun=not args.no_rerun,
        progress=not args.no_progress,
    )
    main(cfg)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from pipeline.experiments.bench import BenchConfig, main

    main(list(args.names), BenchConfig(quick=args.quick, seed=args.seed, full=args.full))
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
    from pathlib import Path

    from pipeline.experiments.learn import LearnConfig, main, main_trials

    options: dict[str, str] = _parse_options(args.set)
    if args.preset:
        options["preset"] = args.preset
    cfg = LearnConfig(
        task=args.task,
        episodes=args.episodes,
        seed=args.seed,
        out=Path(args.out),
        agent=args.agent,
        options=options,
        progress=not args.no_progress,
        record=Path(args.record) if args.record else None,
        source=Path(args.source) if args.source else None,
        mapping=Path(args.mapping) if args.mapping else None,
        merge=args.merge,
        rerun=Path(args.rerun) if args.rerun else None,
    )
    if args.trials:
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
    from pathlib import Path

    path = Path(args.path)
    if path.is_dir():
        if args.out is None:
            raise CliError(
                f"{path} is a dataset folder: say where to write the recording with --out FILE.rrd"
            )
        from replay.dataset import dataset_to_recording

        episodes, steps = dataset_to_recording(path, args.out)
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
    from pipeline.store.record import RecordConfig, RecordInterrupted, record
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
        progress=not args.quiet,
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
    from pipeline.store.verify import repair, verify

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
    from pathlib import Path

    from pipeline.experiments.backends import BackendConfig
    from pipeline.experiments.experiment import ExperimentConfig, main

    backend = BackendConfig(backend=args.backend, workers=args.workers, address=args.address)
    if args.address and args.backend != "ray":
        raise CliError("--address needs --backend ray")
    cfg = ExperimentConfig(
        name=args.name, trials=args.trials, episodes=args.episodes, out=Path(args.out), seed=args.seed,
        backend=backend, checkpoint_seconds=args.checkpoint_seconds, only=tuple(args.only or ()),
        rmax_options=_parse_options(args.set), index_options={"merge": args.merge} if args.merge else {},
    )  # fmt: skip
    main(cfg)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser, sub = cli_args.new_parser()
    handlers = {
        cli_args.add_tasks: cmd_tasks,
        cli_args.add_demo: cmd_demo,
        cli_args.add_bench: cmd_bench,
        cli_args.add_learn: cmd_learn,
        cli_args.add_replay: cmd_replay,
        cli_args.add_record: cmd_record,
        cli_args.add_inspect: cmd_inspect,
        cli_args.add_convert: cmd_convert,
        cli_args.add_verify: cmd_verify,
        cli_args.add_experiment: cmd_experiment,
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
    args = build_parser().parse_args(argv)
    _stacks_on_sigusr1()
    try:
        return int(args.func(args))
    except (CliError, ValueError, FileNotFoundError) as exc:
        print(f"timbrel {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"timbrel {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Output piped into `head` and the like: stop quietly, as Unix tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
