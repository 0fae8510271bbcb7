"""The `timbrel` command: it parses arguments and calls the pipeline, nothing more."""

from __future__ import annotations

import argparse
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
    from pipeline.experiments.demo import DemoConfig, main

    main(DemoConfig(seed=args.seed))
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

    p = sub.add_parser("demo", help="run the main job end to end in a few minutes")
    p.add_argument("--seed", type=int, default=0, help="seed of the run (default: 0)")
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
    p.add_argument("--agent", default="fitted-rmax", help="agent name (default: fitted-rmax)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_learn)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (CliError, ValueError, FileNotFoundError) as exc:
        print(f"timbrel {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"timbrel {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
