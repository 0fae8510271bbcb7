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
