"""The body of `timbrel bench`: the benchmarks of `pipeline.bench`, each against its in-process baseline."""

from __future__ import annotations

import argparse

from pipeline.commands.options import show_progress


def cmd_bench(args: argparse.Namespace) -> int:
    from pipeline.bench.table import BenchConfig, main

    cfg = BenchConfig(quick=args.quick, seed=args.seed, progress=show_progress(args), full=args.full)
    main(list(args.names), cfg)
    return 0
