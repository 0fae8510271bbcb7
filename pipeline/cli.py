"""The `timbrel` command: it parses arguments and calls the pipeline, nothing more."""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import sys
from collections.abc import Sequence

import pipeline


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

    main(list(args.names), BenchConfig(quick=args.quick, seed=args.seed))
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
        rmax_options=_parse_options(args.set),
    )  # fmt: skip
    main(cfg)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="timbrel",
        description="TIMBREL: transfer instances from a source task into Fitted R-MAX on a target task "
        "(Taylor, Jong & Stone, ECML 2008).",
    )
    parser.add_argument("--version", action="version", version=f"timbrel {pipeline.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("tasks", help="list the Mountain Car tasks, their variables, actions and physics")
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser(
        "demo",
        help="record a source task, transfer to the target, compare, plot and replay (a few minutes)",
        description="Record mc2d-standard with Fitted R-MAX, learn mc3d with and without TIMBREL on the same "
        "seeds, print a comparison table, save OUT/comparison.png and write OUT/timbrel.rrd.",
    )
    p.add_argument("--out", default="demo-out", help="output folder, overwritten (default: demo-out)")
    p.add_argument("--source-episodes", type=int, default=100, help="source episodes (default: 100)")
    p.add_argument("--target-episodes", type=int, default=30, help="target episodes per trial (default: 30)")
    p.add_argument("--trials", type=int, default=2, help="target trials per condition (default: 2)")
    p.add_argument("--seed", type=int, default=0, help="first seed; trials use SEED.. (default: 0)")
    p.add_argument("--no-rerun", action="store_true", help="do not write the rerun recording")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "bench",
        help="measure speed against baselines run in the same process",
        description="Print a table of our speed next to a baseline measured in the same run, with the ratio.",
    )
    p.add_argument(
        "names", nargs="*", help="benchmarks to run (default: all): store, agent, transfer, replay"
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run, numbers not meaningful)")
    p.add_argument("--seed", type=int, default=0, help="seed of the benchmark runs (default: 0)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "learn",
        help="run one trial of Fitted R-MAX on a task and write a per-episode table and a curve",
        description="Run one learning trial. The output folder gets episodes.parquet (episode, steps, "
        "return, goal, wall seconds, fraction of (x, a) known, planning backups, source statistics), "
        "config.json, task.json and curve.png.",
    )
    p.add_argument("--task", default="mc3d", help="task id (see `timbrel tasks`; default: mc3d)")
    p.add_argument("--episodes", type=int, default=200, help="number of episodes (default: 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start perturbation (default: 0)")
    p.add_argument("--out", required=True, help="output folder, e.g. runs/mc3d-s0")
    p.add_argument(
        "--preset",
        help="Fitted R-MAX preset: paper (mc3d default), mc2d (2D default), original (the C++ defaults)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field, e.g. --set breadth=0.3 (repeatable)",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=0,
        help="run seeds 0..N-1 into OUT/seed-K and print the paper's summary figures (default: one trial)",
    )
    p.add_argument(
        "--record",
        metavar="DIR",
        help="also write every observed instance as a dataset (Parquet + MCAP) in DIR "
        "(with --trials: DIR/seed-K)",
    )
    p.add_argument(
        "--source",
        metavar="DIR",
        help="TIMBREL: a recorded source-task dataset (timbrel record); its translated instances fill in "
        "the models of (x, a) that the target's own data cannot yet estimate",
    )
    p.add_argument(
        "--mapping",
        metavar="FILE",
        help="inter-task mapping TOML for --source (default: the built-in mapping for the two tasks)",
    )
    p.add_argument("--agent", default="fitted-rmax", help="agent name (default: fitted-rmax)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--rerun", metavar="FILE.rrd",
        help="also log the run to a rerun recording (overwritten; with --trials: FILE-seed-K.rrd); "
        "open it with `timbrel replay FILE.rrd`",
    )  # fmt: skip
    p.set_defaults(func=cmd_learn)

    p = sub.add_parser(
        "replay",
        help="turn a dataset into a rerun recording, or open a recording in the rerun viewer",
        description="`timbrel replay DATASET_DIR --out FILE.rrd` draws a recorded dataset's episodes "
        "(the car on the mountain, its trajectory and actions, steps and return per episode) into a rerun "
        "recording. "
        "`timbrel replay FILE.rrd` opens a recording in the rerun viewer; `--web` serves the web viewer on "
        "localhost instead.",
    )
    p.add_argument("path", help="a dataset folder (with --out) or a .rrd recording")
    p.add_argument("--out", metavar="FILE.rrd", help="write the dataset's recording here (overwritten)")
    p.add_argument("--web", action="store_true", help="serve the web viewer on http://127.0.0.1:PORT")
    p.add_argument("--port", type=int, default=9090, help="web viewer port; gRPC uses PORT+1 (default: 9090)")
    p.add_argument(
        "--summary", action="store_true", help="print the recording's entities and counts, no viewer"
    )
    p.set_defaults(func=cmd_replay)

    _add_store_commands(sub)

    p = sub.add_parser(
        "experiment",
        help="reproduce a figure of the paper: resumable trials, plot, t-tests, report.md",
        description="Run the paper's experiments (Section 6) as sets of independent trials, then write "
        "per-episode tables, curves.png, ttests.csv, success.csv, wall_time.csv and report.md to OUT/NAME/. "
        "Rerunning the same command resumes: finished trials are never run again. "
        "fig3: Fitted R-MAX vs Sarsa on mc3d; fig4a: no transfer vs TIMBREL from 100 mc2d-standard "
        "episodes; fig5a: sources of 5, 10, 20, 100 episodes; fig5b: sources mc2d-nogoal and "
        "mc2d-highpower; all: the four; smoke: a small check of the machinery (random, bang-bang, Sarsa).",
    )
    p.add_argument("name", help="fig3, fig4a, fig5a, fig5b, all, or smoke")
    p.add_argument("--trials", type=int, default=None, help="trials per condition (default: the paper's 12)")
    p.add_argument(
        "--episodes", type=int, default=None,
        help="episodes per trial for every condition (default: the paper's: 1000; Sarsa in fig3: 20000)",
    )  # fmt: skip
    p.add_argument(
        "--workers", type=int, default=2, help="trials run at once (default: 2; 1: in this process)"
    )
    p.add_argument(
        "--backend", choices=["local", "ray"], default="local",
        help="local: worker processes on this machine (default); ray: Ray tasks (pip install 'timbrel[ray]')",
    )  # fmt: skip
    p.add_argument("--address", default=None, help="with --backend ray: an existing cluster (e.g. auto)")
    p.add_argument("--out", default="datasets/results", help="results folder (default: datasets/results)")
    p.add_argument("--seed", type=int, default=0, help="trial k uses seed SEED + k (default: 0)")
    p.add_argument(
        "--only", action="append", metavar="CONDITION",
        help="run only this condition (its label or folder name, e.g. sarsa); repeatable; the report "
        "still lists every condition",
    )  # fmt: skip
    p.add_argument(
        "--checkpoint-seconds", type=float, default=120.0,
        help="pickle each running trial's agent and task this often, so a rerun continues it after a kill "
        "(default: 120; 0: never, a killed trial restarts)",
    )  # fmt: skip
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="override a Fitted R-MAX config field in every target Fitted R-MAX condition, e.g. "
        "--set breadth=0.3 (repeatable; sources keep their defaults); results differ: use a new --out",
    )  # fmt: skip
    p.set_defaults(func=cmd_experiment)
    return parser


def _add_store_commands(sub: argparse._SubParsersAction) -> None:
    from pathlib import Path

    from pipeline.agents import AGENTS
    from pipeline.tasks import SPECS

    p = sub.add_parser(
        "record",
        help="run an agent on a task and record its tuples as a dataset",
        description="Run an agent on a task and write every (s, a, r, s') tuple to a dataset folder: "
        "manifest.json, tuples.parquet and tuples.mcap. Every finished episode is flushed, so a crash "
        "loses at most the episode in progress (recover with timbrel verify --repair).",
    )
    p.add_argument(
        "--task", default="mc2d-standard", choices=list(SPECS), help="task id (default: mc2d-standard)"
    )
    p.add_argument("--agent", default="random", help=f"agent: {', '.join(sorted(AGENTS))} (default: random)")
    p.add_argument("--episodes", type=int, default=100, help="episodes to record (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trial: task and agent (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to create")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--append", action="store_true", help="add episodes to the dataset in --out")
    mode.add_argument("--overwrite", action="store_true", help="replace the dataset in --out")
    p.add_argument("--format", choices=["parquet", "mcap", "both"], default="both", help="(default: both)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--rerun", type=Path, metavar="FILE.rrd",
        help="also log the run to a rerun recording (overwritten); open it with `timbrel replay FILE.rrd`",
    )  # fmt: skip
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("inspect", help="summarize a dataset; --plot draws its state-space coverage")
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="write a coverage plot (states by action)")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("convert", help="rebuild one format of a dataset from the other")
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--to", choices=["parquet", "mcap"], required=True, help="format to (re)build")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser(
        "verify",
        help="check a dataset's checksums, formats and episodes; --repair recovers a crashed one",
        description="Check the manifest, each file's SHA-256, the columns and types, that next_state of "
        "step t equals state of step t+1, that episode lengths match the manifest and that all formats "
        "agree. --repair first rebuilds every format from the best surviving copy (e.g. after kill -9).",
    )
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--repair", action="store_true", help="recover every finished episode, then verify")
    p.set_defaults(func=cmd_verify)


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
