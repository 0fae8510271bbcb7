"""The `timbrel` parser: dispatch only, every path checked, the experiment list from the registry."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.cli import args as cli_args

PATHS = {
    "tasks": {"file"},
    "demo": {"out"},
    "learn": {"out", "record", "source", "mapping", "rerun"},
    "replay": {"path", "out"},
    "record": {"out", "rerun"},
    "inspect": {"dir", "plot"},
    "convert": {"dir"},
    "verify": {"dir"},
    "experiment": {"out", "mapping"},
    "summarize": {"folders", "out", "root"},
    "reproduce": {"markers"},
    "evaluate": {"run", "out"},
    "export": {"dir", "root"},
    "import": {"out", "root"},
    "mapping search": {"source", "target_data", "out"},
    "mapping study": {"out"},
}
"""Every command's path arguments (`import`'s SOURCE is a Minari name, `minari:NAME`, not a path)."""


CHECKED = (cli_args.path, cli_args.file_path, cli_args.folder_path, cli_args.mapping_file)
"""The checked path type and its narrower forms (a file; a folder other than the root; learn's mapping
file, or `auto`)."""


def _sub(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    found = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(found[0].choices) if found else {}


def commands() -> dict[str, argparse.ArgumentParser]:
    return _sub(cli.build_parser())


def leaves() -> dict[str, argparse.ArgumentParser]:
    """Every command, and every verb of a command that has verbs (`mapping search`)."""
    out = {}
    for name, p in commands().items():
        verbs = _sub(p)
        out.update({f"{name} {v}": q for v, q in verbs.items()} if verbs else {name: p})
    return out


def test_every_path_argument_is_the_checked_path_type() -> None:
    found = {name: {a.dest for a in p._actions if a.type in CHECKED} for name, p in leaves().items()}
    assert {name: dests for name, dests in found.items() if dests} == PATHS
    bare = [(name, a.dest) for name, p in leaves().items() for a in p._actions if a.type in (Path, str)]
    assert not bare


@pytest.mark.parametrize(
    "args",
    [("export", "", "--to", "minari"), ("export", "d", "--to", "minari", "--root", ""),
     ("import", "minari:x/y-v0", "--out", ""), ("import", "minari:x/y-v0", "--out", "d", "--root", " ")],
)  # fmt: skip
def test_an_empty_minari_path_is_refused_at_the_boundary(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...]
) -> None:
    assert cli.main(list(args)) == 2
    err = capsys.readouterr().err.strip()
    assert "expected a path" in err and err.count("\n") == 0


def test_every_command_body_lives_in_commands() -> None:
    for name, p in commands().items():
        body = p.get_default("func")
        assert body.__module__.startswith("pipeline.commands."), name
        assert body.__name__ == f"cmd_{name}"


def test_experiment_help_lists_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    from pipeline.experiments.registry import EXPERIMENTS

    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["experiment", "--help"])
    shown = " ".join(capsys.readouterr().out.split())
    for e in EXPERIMENTS.values():
        assert f"{e.name} {' '.join(e.title.split())} ({len(e.conditions)} conditions" in shown
    figures = ", ".join(e.name for e in EXPERIMENTS.values() if not e.hidden)
    assert f"all every paper figure: {figures}" in shown and "sensitivity.csv" in shown
