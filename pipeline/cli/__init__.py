"""The `timbrel` command: it parses the arguments and calls the command's body, nothing more.

The parsers are in `args.py` and `store_args.py`; every body is a `cmd_NAME(args)` in
`pipeline.commands`, which imports what it runs only when called, so that `timbrel --help`
stays light. `main` turns the errors a body raises into one line and an exit status.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import sys
from collections.abc import Sequence

from pipeline.cli import args as cli_args
from pipeline.cli import evaluate_args, experiment_args, mapping_args
from pipeline.cli import store_args as cli_store_args
from pipeline.commands import dataset, runs
from pipeline.commands.bench import cmd_bench
from pipeline.commands.errors import (
    INTERRUPTED,
    TERMINATED,
    CliError,
    Terminated,
    error_line,
    sigterm_as_interrupt,
)
from pipeline.commands.evaluate import cmd_evaluate
from pipeline.commands.mapping import cmd_mapping
from pipeline.commands.replay import cmd_replay
from pipeline.commands.summarize import cmd_summarize
from pipeline.commands.tasks import cmd_tasks


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command; `args.func` is the body of the one on the command line."""
    parser, sub = cli_args.new_parser()
    handlers = {
        cli_args.add_tasks: cmd_tasks,
        cli_args.add_demo: runs.cmd_demo,
        cli_args.add_bench: cmd_bench,
        cli_args.add_learn: runs.cmd_learn,
        evaluate_args.add_evaluate: cmd_evaluate,
        cli_args.add_replay: cmd_replay,
        cli_store_args.add_record: dataset.cmd_record,
        cli_store_args.add_inspect: dataset.cmd_inspect,
        cli_store_args.add_convert: dataset.cmd_convert,
        cli_store_args.add_verify: dataset.cmd_verify,
        experiment_args.add_experiment: runs.cmd_experiment,
        experiment_args.add_summarize: cmd_summarize,
        experiment_args.add_reproduce: runs.cmd_reproduce,
        cli_store_args.add_export: dataset.cmd_export,
        cli_store_args.add_import: dataset.cmd_import,
        mapping_args.add_mapping: cmd_mapping,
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
