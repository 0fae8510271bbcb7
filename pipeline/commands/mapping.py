"""`timbrel mapping search`: rank candidate inter-task mappings on the target's own data, write the best.

    timbrel mapping search SOURCE_DATASET --target mc3d --episodes 1 --out found.toml

prints every candidate alternative of χ_S with its best action table, best
first (`--json` for the whole result), and writes the kept alternatives as a
mapping file that `timbrel learn --mapping` takes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the body imports them when it runs: `timbrel --help` stays light
    from pipeline.tasks.spec import TaskSpec
    from pipeline.transfer.search import SearchResult
    from pipeline.transfer.source import SourceInstances


@dataclass
class SearchCommand:
    """One `timbrel mapping search`."""

    source: Path
    """The source dataset folder."""
    target: str
    """The target task id."""
    target_data: Path | None = None
    """A dataset of the target's own instances; else the target learner runs alone for `episodes`."""
    episodes: int = 1
    """Episodes of the target learner alone, when there is no `target_data`."""
    seed: int = 0
    """Seed of that run."""
    options: dict[str, Any] = field(default_factory=dict)
    """Fitted R-MAX settings (`--set`): the averager's, and the learner's when it runs alone."""
    keep_within: float = 0.25
    """Alternatives explaining at least 1 - this of what the best explains are written together."""
    top: int = 10
    """Rows of the printed table."""
    out: Path | None = None
    """Where to write the best mapping (TOML)."""
    json: bool = False
    """Print the whole result as JSON instead of a table."""


def _target_instances(cmd: SearchCommand, spec: TaskSpec) -> SourceInstances:
    from pipeline.experiments.target_data import learn_alone
    from pipeline.transfer.source import from_dataset

    if cmd.target_data is None:
        return learn_alone(spec, cmd.episodes, cmd.seed, options=cmd.options)
    data = from_dataset(cmd.target_data)
    if data.task.id != spec.id:
        raise ValueError(
            f"--target-data {cmd.target_data} holds task {data.task.id!r}, not the target {spec.id!r}"
        )
    return data


def _print_table(result: SearchResult, top: int, seconds: float) -> None:
    n_alt = len(result.ranked)
    print(
        f"mapping search {result.source.id} -> {result.target.id}: {result.scored:,} candidates scored "
        f"({n_alt} alternatives x {result.target.n_actions} target actions x {result.source.n_actions} "
        f"source actions) on {result.target_instances:,} target and {result.source_instances:,} source "
        f"instances in {seconds:.2f} s; predicting no change: error {result.null_error:.3f}"
    )
    print(f"{'rank':>4}  {'error':>7}  {'spread':>7}  {'unpred.':>7}  {'explains':>8}  alternative (actions)")
    for rank, alt in enumerate(result.ranked[:top], start=1):
        mark = "*" if alt in result.kept else " "
        actions = ", ".join(f"{t}->{s}" for t, s in alt.actions)
        print(
            f"{rank:>3}{mark}  {alt.error:7.3f}  {alt.spread:7.3f}  {alt.unpredicted:7.1%}  "
            f"{result.explained(alt):8.1%}  {alt.label}  ({actions})"
        )
    if n_alt > top:
        print(f"      ... {n_alt - top} more (--top {n_alt} shows all)")
    print(f"* kept: {len(result.kept)} alternative(s)")


def _comment(result: SearchResult, cmd: SearchCommand) -> str:
    data = (
        f"--target-data {cmd.target_data}"
        if cmd.target_data
        else f"--episodes {cmd.episodes} --seed {cmd.seed}"
    )
    return (
        f"Inter-task mapping {result.source.id} -> {result.target.id}, found by timbrel mapping search\n"
        f"({cmd.source} {data}): {result.scored} candidates scored on {result.target_instances} target\n"
        f"instances; kept {len(result.kept)} alternative(s), each with its own best action table."
    )


def run(cmd: SearchCommand) -> SearchResult:
    """Search, print the table (or JSON) and write the mapping file; the result."""
    import tomllib

    from pipeline import tasks
    from pipeline.agents.fitted_rmax.config import resolve_config
    from pipeline.transfer.mapping import parse_mapping
    from pipeline.transfer.search import SearchConfig, search_mappings
    from pipeline.transfer.source import from_dataset

    spec = tasks.get_spec(cmd.target)
    rmax, _ = resolve_config(spec, cmd.options)
    config = SearchConfig.of_learner(rmax, cmd.keep_within)
    if cmd.out is not None and cmd.out.exists() and not cmd.out.is_file():
        raise ValueError(f"--out {cmd.out}: not a regular file; name a .toml file to write")
    source = from_dataset(cmd.source)
    start = time.perf_counter()
    target = _target_instances(cmd, spec)
    result = search_mappings(source, target, config)
    seconds = time.perf_counter() - start
    if cmd.json:
        json.dump(result.to_dict(seconds), sys.stdout, indent=1)
        print()
    else:
        _print_table(result, cmd.top, seconds)
    if cmd.out is not None:
        text = result.mapping_file(_comment(result, cmd))
        parse_mapping(tomllib.loads(text), result.source, result.target, str(cmd.out))  # it must load
        tmp = cmd.out.with_name(f".{cmd.out.name}.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(cmd.out)
        if not cmd.json:
            print(f"wrote {cmd.out}")
    return result


def cmd_mapping(args: argparse.Namespace) -> int:
    """`timbrel mapping search|study` from parsed arguments."""
    from pipeline.commands.options import parse_options

    if args.verb == "study":
        return study(args)
    run(
        SearchCommand(
            source=args.source,
            target=args.target,
            target_data=args.target_data,
            episodes=args.episodes,
            seed=args.seed,
            options={**parse_options(args.set), **({"preset": args.preset} if args.preset else {})},
            keep_within=args.keep_within,
            top=args.top,
            out=args.out,
            json=args.json,
        )
    )
    return 0


def study(args: argparse.Namespace) -> int:
    """`timbrel mapping study`: run the seeds not done yet, then write the report."""
    from pipeline.analysis.mapping_report import write_report
    from pipeline.experiments.mapping_study import run_study

    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {args.out}: not a folder; name the results folder")
    if not args.report:
        run_study(args.out, args.seeds, args.workers)
    print(f"wrote {write_report(args.out)}")
    return 0
