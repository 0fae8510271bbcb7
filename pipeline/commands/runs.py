"""The bodies of `timbrel learn`, `demo`, `experiment` and `reproduce`: each builds its run's typed config.

Each `cmd_NAME(args)` reads the parsed arguments into the config of its run
(`learn.LearnConfig`, `demo.DemoConfig`, `experiment.ExperimentConfig`),
calls the run and prints what it wrote; it returns the exit status. The runs
are imported inside, so that `timbrel --help` imports none of them.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pipeline.commands.errors import CliError
from pipeline.commands.options import parse_options, show_progress

if TYPE_CHECKING:
    from pipeline.analysis.measure import Measure
    from pipeline.core.loop import EpisodeResult
    from pipeline.experiments.pair import PairConfig


def cmd_demo(args: argparse.Namespace) -> int:
    from pipeline.commands.demo import DemoConfig, main

    cfg = DemoConfig(
        out=args.out,
        source_episodes=args.source_episodes,
        target_episodes=args.target_episodes,
        seeds=tuple(range(args.seed, args.seed + args.trials)),
        rerun=not args.no_rerun,
        progress=show_progress(args),
        options=parse_options(args.set),
    )
    main(cfg)
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    from pipeline.commands.learn import LearnConfig, main, main_trials

    options: dict[str, str] = parse_options(args.set)
    if args.preset:
        options["preset"] = args.preset
    cfg = LearnConfig(
        task=args.task,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        agent=args.agent,
        options=options,
        progress=show_progress(args),
        record=args.record,
        source=args.source[0] if args.source and len(args.source) == 1 else args.source,
        mapping=args.mapping,
        mapping_episodes=args.mapping_episodes,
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
    from pipeline.analysis.measure import measure_of

    results = main(cfg)
    print(outcome_line(results, measure_of(str(cfg.task))))
    searched = ", mapping-search.json, mapping.toml" if cfg.mapping_episodes is not None else ""
    print(f"wrote {cfg.out}/episodes.parquet, config.json, task.json, curve.png{searched}")
    if cfg.rerun is not None:
        print(f"wrote {cfg.rerun}; open it with `timbrel replay {cfg.rerun}`")
    return 0


def outcome_line(results: list[EpisodeResult], measure: Measure) -> str:
    """What a run did, in its task's words: goals for a goal task, else its mean return and successes."""
    from pipeline.analysis.measure import STEPS

    won = [r.episode + 1 for r in results if r.success]
    steps = f"{len(results)} episodes, {sum(r.steps for r in results)} steps"
    if measure == STEPS:
        first = f"first goal in episode {won[0]}" if won else "goal never reached"
        return f"{steps}, {len(won)} goals, {first}"
    mean = sum(r.ret for r in results) / max(len(results), 1)
    first = f"first success in episode {won[0]}" if won else "no episode succeeded"
    return f"{steps}, mean return {mean:.4g} (higher is better), {len(won)} successes, {first}"


PAIR_ONLY = ("source", "target", "mapping", "source_episodes", "preset")
"""`timbrel experiment` options only `transfer` takes."""


def cmd_experiment(args: argparse.Namespace) -> int:
    from pipeline.commands.experiment import ExperimentConfig, main, run_transfer
    from pipeline.experiments.backends import BackendConfig

    backend = BackendConfig(backend=args.backend, workers=args.workers, address=args.address)
    if args.address and args.backend != "ray":
        raise CliError("--address needs --backend ray")
    transfer = args.name == "transfer"
    given = [f"--{name.replace('_', '-')}" for name in PAIR_ONLY if getattr(args, name) is not None]
    if given and not transfer:
        raise CliError(f"{', '.join(given)}: only for `timbrel experiment transfer`, not {args.name}")
    timing = args.timing_episodes
    cfg = ExperimentConfig(
        name=args.name, trials=None if transfer else args.trials,
        episodes=None if transfer else args.episodes,
        out=args.out, seed=args.seed, backend=backend, checkpoint_seconds=args.checkpoint_seconds,
        only=tuple(args.only or ()), rmax_options={} if transfer else parse_options(args.set),
        index_options={"merge": args.merge} if args.merge else {}, progress=show_progress(args),
        timing_episodes=(3 if transfer or args.dry_run else 0) if timing is None else timing,
        dry_run=args.dry_run,
        task=args.task,
    )  # fmt: skip
    if transfer:
        run_transfer(_pair(args), cfg)
    else:
        main(cfg)
    return 0


def _pair(args: argparse.Namespace) -> PairConfig:
    from pipeline.experiments.pair import PairConfig

    missing = [f"--{name}" for name in ("source", "target") if getattr(args, name) is None]
    if missing:
        raise CliError(
            f"`timbrel experiment transfer` needs {' and '.join(missing)} TASK (see `timbrel tasks`)"
        )
    options: dict[str, str] = parse_options(args.set)
    if args.preset:
        options["preset"] = args.preset
    defaults = PairConfig(args.source, args.target)
    return PairConfig(
        source=args.source, target=args.target, mapping=args.mapping, options=options,
        source_episodes=args.source_episodes or defaults.source_episodes,
        episodes=args.episodes or defaults.episodes, trials=args.trials or defaults.trials,
    )  # fmt: skip


def cmd_reproduce(args: argparse.Namespace) -> int:
    from pipeline.experiments.reproduce import reproduce

    differ = 0
    for marker in args.markers:
        done = reproduce(marker, args.episodes)
        verdict = "identical" if done.difference is None else f"DIFFERS: {done.difference}"
        print(f"{marker}: {done.episodes} episodes, {len(done.columns)} columns: {verdict}")
        differ += done.difference is not None
    return 1 if differ else 0
