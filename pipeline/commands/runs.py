"""The bodies of `timbrel learn`, `demo`, `experiment` and `reproduce`: each builds its run's typed config.

Each `cmd_NAME(args)` reads the parsed arguments into the config of its run
(`learn.LearnConfig`, `demo.DemoConfig`, `experiment.ExperimentConfig`),
calls the run and prints what it wrote; it returns the exit status. The runs
are imported inside, so that `timbrel --help` imports none of them.
"""

from __future__ import annotations

import argparse

from pipeline.commands.errors import CliError
from pipeline.commands.options import parse_options, show_progress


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
    goals = [r.episode + 1 for r in results if r.success]
    first = f"first goal in episode {goals[0]}" if goals else "goal never reached"
    print(f"{len(results)} episodes, {sum(r.steps for r in results)} steps, {len(goals)} goals, {first}")
    print(f"wrote {cfg.out}/episodes.parquet, config.json, task.json, curve.png")
    if cfg.rerun is not None:
        print(f"wrote {cfg.rerun}; open it with `timbrel replay {cfg.rerun}`")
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
        rmax_options=parse_options(args.set), index_options={"merge": args.merge} if args.merge else {},
        progress=show_progress(args),
    )  # fmt: skip
    main(cfg)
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
