"""The crash matrix: every writing command killed at many points, then `timbrel verify --repair`.

For each command, an uninterrupted run (`crash_child` counting its events) gives the reference dataset
and the number of events E; then the command is run again from the same starting folder and killed at
each chosen event (a write cut in half, or before a rename or removal). After each kill the harness
counts the episodes of the reference that some surviving copy holds whole (any format, final file,
`.tmp` or journal), runs `verify --repair` and checks that the dataset is complete, that both formats
hold the same tuples, that they are the reference's first episodes, and that none of the surviving ones
is missing: `lost` counts those, and must be 0.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pipeline import cli
from pipeline.commands.record import RecordConfig, record
from pipeline.store import STORAGES, TupleArrays, open_dataset
from pipeline.store.manifest import read_manifest
from pipeline.store.verify import verify

from .test_proof import as_an_interrupted_import_leaves_it

DATA_FILES = ["manifest.json", *sorted(s.filename for s in STORAGES.values())]
TIMEOUT = 300


@dataclass(frozen=True)
class Size:
    """How big a matrix: episodes per recording and kill points per command."""

    episodes: int
    """Episodes the commands record (short `mc2d-highpower` bang-bang episodes, about 106 steps)."""
    points: int | None
    """Kill points per command, spread evenly over its events; None: every event."""


SMALL = Size(episodes=4, points=2)
LARGE = Size(episodes=8, points=None)


@dataclass(frozen=True)
class Command:
    """One writing command of the matrix."""

    name: str
    argv: Callable[[Path, Path, Size], list[str]]
    """The command line, given the case folder, the shared folder (Minari root) and the size."""
    setup: Callable[[Path, Path, Size], None] = lambda case, shared, size: None
    """Makes the case folder's state before the command runs."""
    watch: str = "ds"
    """The folder (under the case) whose events are counted and killed at."""


@dataclass
class Result:
    """What the matrix found for one command."""

    command: str
    events: int = 0
    points: list[int] = field(default_factory=list)
    """The events it was killed at (a run that made fewer events than the point ended on its own)."""
    lost: int = 0
    """Episodes some surviving copy held whole that the repaired dataset lacks."""


def _record_args(size: Size, seed: int = 0) -> list[str]:
    return [
        "--task", "mc2d-highpower", "--agent", "bang-bang", "--episodes", str(size.episodes),
        "--seed", str(seed), "--quiet",
    ]  # fmt: skip


def _recorded(case: Path, shared: Path, size: Size) -> None:
    """A whole dataset `ds`, recorded in-process (the starting state of the commands that change one)."""
    cfg = RecordConfig(
        out=case / "ds", task="mc2d-highpower", agent="bang-bang", episodes=size.episodes, progress=False
    )
    record(cfg)


def _damaged(case: Path, shared: Path, size: Size) -> None:
    """A dataset whose MCAP file lost its end: `convert --to mcap` rebuilds it."""
    _recorded(case, shared, size)
    mcap = case / "ds" / "tuples.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-300])


def _crashed(case: Path, shared: Path, size: Size) -> None:
    """As a killed `import` leaves a dataset (what `verify --repair` starts from)."""
    _recorded(case, shared, size)
    as_an_interrupted_import_leaves_it(case / "ds")


def _exported(shared: Path, size: Size) -> None:
    """The Minari dataset `tests/crash-v0` under `shared/minari` that `import` reads."""
    if (shared / "minari" / "tests" / "crash-v0").is_dir():
        return
    _recorded(shared, shared, size)
    argv = ["export", str(shared / "ds"), "--to", "minari", "--name", "tests/crash-v0"]
    assert cli.main([*argv, "--root", str(shared / "minari")]) == 0


def _record(case: Path, shared: Path, size: Size) -> list[str]:
    return ["record", *_record_args(size), "--out", str(case / "ds")]


def _append(case: Path, shared: Path, size: Size) -> list[str]:
    return ["record", *_record_args(size, seed=1), "--append", "--out", str(case / "ds")]


def _convert(case: Path, shared: Path, size: Size) -> list[str]:
    return ["convert", str(case / "ds"), "--to", "mcap"]


def _repair(case: Path, shared: Path, size: Size) -> list[str]:
    return ["verify", "--repair", str(case / "ds")]


def _import(case: Path, shared: Path, size: Size) -> list[str]:
    root = str(shared / "minari")
    return ["import", "minari:tests/crash-v0", "--root", root, "--out", str(case / "ds")]


def _export(case: Path, shared: Path, size: Size) -> list[str]:
    minari = ["--to", "minari", "--name", "tests/out-v0", "--root", str(case / "minari")]
    return ["export", str(case / "ds"), *minari]


def _learn(case: Path, shared: Path, size: Size) -> list[str]:
    run = ["--out", str(case / "run"), "--checkpoint-seconds", "0"]
    return ["learn", *_record_args(size), "--record", str(case / "ds"), *run]


COMMANDS = [
    Command("record", _record),
    Command("record --append", _append, _recorded),
    Command("convert", _convert, _damaged),
    Command("verify --repair", _repair, _crashed),
    Command("import", _import),
    Command("export", _export, _recorded, watch="."),
    Command("learn --record", _learn),
]


def run_child(argv: list[str], watch: Path, kill_at: int | None, events: Path | None) -> int:
    """Run `timbrel ARGV` in a child that kills itself at event `kill_at`; returns its exit status."""
    spec = {"argv": argv, "watch": str(watch), "kill_at": kill_at, "events": str(events) if events else None}
    done = subprocess.run(
        [sys.executable, "-m", "tests.store.crash_child", json.dumps(spec)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert kill_at is not None or done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    return done.returncode


def kill_points(events: int, points: int | None) -> list[int]:
    """`points` events spread evenly over 1..events (every one if None)."""
    if points is None or points >= events:
        return list(range(1, events + 1))
    return sorted({max(1, round(events * (i + 1) / (points + 1))) for i in range(points)})


def surviving_episodes(folder: Path, reference: TupleArrays) -> int:
    """Most of the reference's first episodes that one file of the folder holds whole."""
    if not (folder / "manifest.json").is_file():
        return 0
    task = read_manifest(folder).task
    best = 0
    for storage in STORAGES.values():
        for name in (storage.filename, storage.filename + ".tmp", storage.journal):
            if (folder / name).is_file():
                best = max(best, _leading_episodes(storage.recover(folder / name, task), reference))
    return best


def _leading_episodes(t: TupleArrays, reference: TupleArrays) -> int:
    n = 0
    while n < int(reference.episode[-1]) + 1:
        rows = reference.episode == n
        mine = t.episode == n
        if int(mine.sum()) != int(rows.sum()) or not t.take(mine).equals(reference.take(rows)):
            break
        n += 1
    return n


def repaired_episodes(folder: Path, reference: TupleArrays) -> int:
    """Repair the folder and check it: complete, both formats the reference's first episodes; their count."""
    if not (folder / "manifest.json").is_file():
        assert not any((folder / n).exists() for n in DATA_FILES[1:]), f"{folder}: data without a manifest"
        return 0
    code = cli.main(["verify", "--repair", str(folder)])
    if code != 0:
        return 0  # refused: no finished episode survives (the caller compares with what survived)
    ds = open_dataset(folder)
    assert all(c.ok for c in verify(folder))
    assert sorted(p.name for p in folder.iterdir()) == sorted(f for f in DATA_FILES if (folder / f).exists())
    n = ds.manifest.episodes
    expected = reference.take(reference.episode < n)
    for fmt in ds.manifest.formats:
        assert ds.arrays(format=fmt).equals(expected), f"{folder}: {fmt} is not the reference's first {n}"
    return n


def run_matrix(root: Path, size: Size, commands: list[Command] = COMMANDS) -> list[Result]:
    """Every command of `commands` killed at `size.points` points; a `Result` per command."""
    shared = root / "shared"
    shared.mkdir(parents=True, exist_ok=True)
    _exported(shared, size)
    results = []
    for command in commands:
        results.append(_run_command(root / command.name.replace(" ", "-"), shared, size, command))
    return results


def _run_command(where: Path, shared: Path, size: Size, command: Command) -> Result:
    reference_case = where / "reference"
    command.setup(reference_case, shared, size)
    count = where / "events.txt"
    run_child(command.argv(reference_case, shared, size), reference_case / command.watch, None, count)
    result = Result(command.name, int(count.read_text()))
    reference = open_dataset(reference_case / "ds").arrays()
    for k in kill_points(result.events, size.points):
        case = where / f"kill-{k}"
        command.setup(case, shared, size)
        code = run_child(command.argv(case, shared, size), case / command.watch, k, None)
        assert code in (-signal.SIGKILL, 0), f"{command.name} killed at event {k}: exit {code}"
        if code == -signal.SIGKILL:
            result.points.append(k)
        survived = surviving_episodes(case / "ds", reference)
        kept = repaired_episodes(case / "ds", reference)
        result.lost += max(0, survived - kept)
        if command.name == "export":
            _check_export(case, reference)
        shutil.rmtree(case)
    return result


def _check_export(case: Path, reference: TupleArrays) -> None:
    """A killed export leaves the Minari dataset absent or whole."""
    data = case / "minari" / "tests" / "out-v0" / "data"
    if (data / "metadata.json").is_file():
        from minari import MinariDataset

        assert MinariDataset(data).total_episodes == int(reference.episode[-1]) + 1


def table(results: list[Result]) -> str:
    """The matrix as the Markdown table of docs/datasets.md."""
    lines = ["| command | events | kill points tried | episodes lost |", "|---|---|---|---|"]
    lines += [f"| `{r.command}` | {r.events} | {len(r.points)} | {r.lost} |" for r in results]
    total = sum(len(r.points) for r in results)
    lines.append(f"| all {len(results)} commands | | {total} | {sum(r.lost for r in results)} |")
    return "\n".join(lines)
