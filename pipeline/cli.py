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
    p.set_defaults(func=cmd_experiment)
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
