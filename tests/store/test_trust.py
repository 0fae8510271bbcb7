"""Datasets you can trust: every corruption class through every command that opens a dataset.

Each corruption rewrites a file as if it were genuine (our own format writer, its new checksum in the
manifest), so only the meaning checks can see it. Every refusal is exit 2, one line on stderr, no
traceback; every repair keeps the good copy, never the bad one.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pipeline import cli
from pipeline.store import STORAGES, TupleArrays, open_dataset
from pipeline.store.formats.storage import FileInfo
from pipeline.store.manifest import read_manifest, sha256, write_manifest
from pipeline.store.schema import EpisodeIndex
from pipeline.store.writer import manifest_summary
from pipeline.tasks import get_spec
from tests.conftest import timbrel

from .test_bad_input import fails


def write_copy(
    folder: Path, fmt: str, t: TupleArrays, task: str | None = None, agent: str | None = None
) -> None:
    """Replace one format's file by `t`, written by the store's own writer with the given task and agent
    in its metadata, and put its new checksum in the manifest: an altered file that looks genuine."""
    m = read_manifest(folder)
    starts = np.flatnonzero(np.diff(t.episode, prepend=-1))
    lengths = np.diff(np.append(starts, len(t)))
    index = EpisodeIndex(t.episode[starts], starts, lengths, t.terminated[starts + lengths - 1])
    recorded = replace(m, task=get_spec(task) if task else m.task, agent=agent or m.agent)
    info = FileInfo(recorded.task, recorded.agent, {"manifest": manifest_summary(recorded)})
    storage = STORAGES[fmt]
    w = storage.writer(folder, info.start(), journal=False)
    w.write_episodes(t, index)
    files = {**m.files, storage.filename: w.close(info)}
    write_manifest(folder, replace(m, files=files))


def edit_manifest(folder: Path, change: Callable[[dict], None]) -> None:
    data = json.loads((folder / "manifest.json").read_text())
    change(data)
    (folder / "manifest.json").write_text(json.dumps(data))


def _at(column: str, row: int, value: object, dim: int | None = None) -> Callable[[TupleArrays], TupleArrays]:
    def change(t: TupleArrays) -> TupleArrays:
        values = getattr(t, column)
        if dim is None:
            values[row] = value
        else:
            values[row, dim] = value
        return t

    return change


def _moved_state(row: int, dim: int, value: float) -> Callable[[TupleArrays], TupleArrays]:
    """State `row` (and the next state before it, so the chain holds) set to `value`."""

    def change(t: TupleArrays) -> TupleArrays:
        t.state[row, dim] = value
        t.next_state[row - 1, dim] = value
        return t

    return change


def _both(*changes: Callable[[TupleArrays], TupleArrays]) -> Callable[[TupleArrays], TupleArrays]:
    def change(t: TupleArrays) -> TupleArrays:
        for c in changes:
            t = c(t)
        return t

    return change


def _step_gap(t: TupleArrays) -> TupleArrays:
    t.step[17:106] += 1
    return t


def _episode_gap(t: TupleArrays) -> TupleArrays:
    t.episode[212:] = 3
    return t


def _truncated_early(t: TupleArrays) -> TupleArrays:
    t.terminated[105], t.truncated[105] = False, True
    return t


def _drop_last_episode(t: TupleArrays) -> TupleArrays:
    return t.slice(0, 212)


def _goal_not_terminated(t: TupleArrays) -> TupleArrays:  # mc2d-standard, 500-step episodes
    return _moved_state(18, 0, 0.55)(t)


@dataclass(frozen=True)
class Corruption:
    """One way a dataset goes bad."""

    name: str
    change: Callable[[TupleArrays], TupleArrays]
    """What happens to the tuples of the file(s) it is applied to."""
    message: str
    """What `timbrel verify` says about it."""
    dataset: str = "goal"
    task: str | None = None
    """Task to name in the altered file's metadata (None: the manifest's)."""
    agent: str | None = None


TUPLE_CORRUPTIONS = [
    Corruption(
        "state-out-of-range", _moved_state(17, 0, 5.0), "state x = 5.0 is outside its range [-1.2, 0.6]"
    ),
    Corruption("velocity-out-of-range", _moved_state(17, 1, 0.08), "state x_dot = 0.08 is outside its range"),
    Corruption("next-state-out-of-range", _at("next_state", 105, 0.7, 0), "next_state x = 0.7 is outside"),
    Corruption("nan-state", _moved_state(17, 1, np.nan), "state is not finite"),
    Corruption("inf-reward", _at("reward", 5, np.inf), "reward is not finite"),
    Corruption("bad-action", _at("action", 17, 7), "action 7 is not an action of task mc2d-highpower (0..2)"),
    Corruption("negative-action", _at("action", 3, -1), "action -1 is not an action"),
    Corruption("wrong-reward", _at("reward", 17, -2.0), "reward -2.0 where task mc2d-highpower gives -1.0"),
    Corruption("step-gap", _step_gap, "step does not count 0, 1, 2, ... within its episode at row 17"),
    Corruption("episode-gap", _episode_gap, "found episode 3 at row 212 where episode 2 was expected"),
    Corruption(
        "chain-break", _at("next_state", 17, 0.0, 0), "next_state differs from the state of the next step"
    ),
    Corruption(
        "early-end-flag", _at("truncated", 17, True), "terminated/truncated is set on a row that is not"
    ),
    Corruption(
        "truncated-early", _truncated_early, "reaches the goal (x >= 0.5) but the episode is not terminated"
    ),
    Corruption(
        "terminated-off-goal",
        _at("terminated", 499, True),
        "terminated where next_state does not reach the goal (x >= 0.5)",
        dataset="random2d",
    ),
    Corruption(
        "goal-not-terminated",
        _goal_not_terminated,
        "next_state reaches the goal (x >= 0.5) but the episode is not terminated",
        dataset="random2d",
    ),
    Corruption("dropped-episode", _drop_last_episode, "212 tuples where"),
    Corruption(
        "file-task", lambda t: t, "recorded as task mc2d-standard (its metadata)", task="mc2d-standard"
    ),
    Corruption("file-agent", lambda t: t, "recorded by agent random (its metadata)", agent="random"),
]
IN_RANGE = Corruption(
    "one-row-differs", _moved_state(17, 0, -0.3), "tuples differ: they differ at episode 0 step 16"
)
"""A change every check lets through: only the other copy shows it."""


def corrupt(folder: Path, c: Corruption, formats: tuple[str, ...]) -> None:
    t = open_dataset(folder).arrays(format="parquet").copy()
    for fmt in formats:
        write_copy(folder, fmt, c.change(t.copy()), c.task, c.agent)


def _tuple_cases() -> list:
    cases = [pytest.param(c, (fmt,), id=f"{c.name}-{fmt}") for c in TUPLE_CORRUPTIONS for fmt in STORAGES]
    cases += [pytest.param(c, tuple(STORAGES), id=f"{c.name}-both") for c in TUPLE_CORRUPTIONS]
    return cases


@pytest.mark.parametrize(("c", "formats"), _tuple_cases())
def test_verify_names_the_problem_and_repair_keeps_the_good_copy(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], c: Corruption, formats: tuple[str, ...]
) -> None:
    ds = copy(c.dataset)
    good = open_dataset(ds).arrays()
    corrupt(ds, c, formats)
    err = fails(capsys, "verify", ds)
    assert c.message in err and "timbrel verify --repair" in err
    if len(formats) == 1:
        assert cli.main(["verify", "--repair", str(ds)]) == 0, capsys.readouterr().err
        kept = next(f for f in STORAGES if f not in formats)
        assert f"from {kept} tuples.{kept}" in capsys.readouterr().out
        for fmt in STORAGES:
            assert open_dataset(ds).arrays(format=fmt).equals(good)
        return
    before = {fmt: sha256(ds / STORAGES[fmt].filename) for fmt in formats}
    err = fails(capsys, "verify", "--repair", ds)
    assert f"{ds}: cannot repair" in err
    assert {fmt: sha256(ds / STORAGES[fmt].filename) for fmt in formats} == before  # nothing blessed


def open_command(command: str, ds: Path, tmp_path: Path) -> list[str | Path]:
    commands: dict[str, list[str | Path]] = {
        "inspect": ["inspect", ds],
        "learn": ["learn", "--task", "mc3d", "--source", ds, "--episodes", "1", "--out", tmp_path / "run"],
        "replay": ["replay", ds, "--out", tmp_path / "run.rrd"],
        "convert": ["convert", ds, "--to", "mcap"],
    }
    return commands[command]


def test_repair_never_blesses_the_bad_copy(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    """The issue's worst case: both files match their checksums, Parquet (the copy repair used to prefer
    on a tie) holds a state off the mountain; repair copied it over MCAP and reported ok."""
    ds = copy("goal")
    good = open_dataset(ds).arrays()
    corrupt(ds, TUPLE_CORRUPTIONS[0], ("parquet",))
    assert cli.main(["verify", "--repair", str(ds)]) == 0
    assert "kept 3 episodes from mcap tuples.mcap" in capsys.readouterr().out
    assert open_dataset(ds).arrays(format="mcap").equals(good)
    assert open_dataset(ds).arrays(format="parquet").equals(good)
    assert cli.main(["verify", str(ds)]) == 0


def test_two_copies_that_pass_but_disagree_are_told_apart_by_the_dynamics(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    """x moved within its range (and the chain kept): every check passes; only the physics shows which copy
    was altered, since the changed next_state no longer follows from its state and action."""
    ds = copy("goal")
    good = open_dataset(ds).arrays()
    corrupt(ds, IN_RANGE, ("parquet",))
    err = fails(capsys, "verify", ds)
    assert IN_RANGE.message in err
    mcap = sha256(ds / "tuples.mcap")
    err = fails(capsys, "convert", ds, "--to", "mcap")
    assert "both pass the checks but they differ at episode 0 step 16" in err and "timbrel verify" in err
    assert sha256(ds / "tuples.mcap") == mcap
    # Documented limit: an open reads one format, so it cannot see what only the other copy shows.
    assert cli.main(["inspect", str(ds)]) == 0
    assert cli.main(["verify", "--repair", str(ds)]) == 0
    assert "kept 3 episodes from mcap tuples.mcap" in capsys.readouterr().out
    assert all(open_dataset(ds).arrays(format=f).equals(good) for f in STORAGES)


def _swap_episodes(t: TupleArrays) -> TupleArrays:
    """Episodes 0 and 1 of `random2d` (500 steps each) in the other order: both orders are lawful."""
    swapped = TupleArrays.concat([t.slice(500, 1000), t.slice(0, 500)], t.n_dims)
    return replace(swapped, episode=t.episode.copy())


def test_two_lawful_copies_that_disagree_are_never_chosen_between(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    write_copy(ds, "parquet", _swap_episodes(open_dataset(ds).arrays().copy()))
    files = {name: sha256(ds / name) for name in ("tuples.parquet", "tuples.mcap")}
    assert "they differ at episode 0 step 0, episode 0 step 1, episode 0 step 2 and" in fails(
        capsys, "verify", ds
    )
    err = fails(capsys, "verify", "--repair", ds)
    assert "both pass every check but they differ at episode 0 step 0" in err
    assert "both follow the task's dynamics there, so neither can be chosen" in err
    assert {name: sha256(ds / name) for name in files} == files


def _task(name: str) -> Callable[[dict], None]:
    return lambda data: data.update(task=get_spec(name).to_dict())


def _shift_length(data: dict) -> None:
    data["episode_lengths"][0] += 1
    data["episode_lengths"][1] -= 1


MANIFEST_CORRUPTIONS = [
    # name, change, what verify says (and an open, after "|" if it says otherwise), whether repair puts it
    # right (from the files) or refuses
    (
        "task",
        _task("mc2d-standard"),
        "recorded as task mc2d-highpower (its metadata), the manifest says",
        False,
    ),
    ("agent", lambda d: d.update(agent="random"), "recorded by agent bang-bang (its metadata)", False),
    (
        "reward range",
        lambda d: d["task"].update(reward_range=[-2.0, -1.0]),
        "as task mc2d-highpower with another reward_range",
        False,
    ),
    ("goals", lambda d: d["episode_goals"].__setitem__(1, False), "its metadata counts 3 goals", True),
    ("lengths", _shift_length, "episode 0 lengths differ from the manifest", True),
    (
        "transitions",
        lambda d: d["episode_lengths"].__setitem__(0, 107),
        "318 tuples where|its metadata counts 318 transitions, where it should count 319",
        True,
    ),
]
MANIFEST_CASES = [pytest.param(*case, id=case[0]) for case in MANIFEST_CORRUPTIONS]


@pytest.mark.parametrize(("name", "change", "message", "repaired"), MANIFEST_CASES)
def test_a_manifest_that_disagrees_with_the_files(
    capsys: pytest.CaptureFixture[str],
    copy: Callable[[str], Path],
    name: str,
    change: Callable[[dict], None],
    message: str,
    repaired: bool,
) -> None:
    ds = copy("goal")
    good, manifest = open_dataset(ds).arrays(), read_manifest(ds)
    edit_manifest(ds, change)
    assert message.split("|")[0] in fails(capsys, "verify", ds)
    if repaired:
        assert cli.main(["verify", "--repair", str(ds)]) == 0
        fixed = read_manifest(ds)
        assert (
            fixed.episode_lengths == manifest.episode_lengths
            and fixed.episode_goals == manifest.episode_goals
        )
        assert open_dataset(ds).arrays(format="mcap").equals(good)
        return
    err = fails(capsys, "verify", "--repair", ds)
    assert "repair never relabels a dataset" in err and "tuples.mcap" in err


def _open_cases() -> list:
    """Every corruption an open can see: of the Parquet file (the format readers open by default), or
    of the manifest; as (dataset, what to do to its folder, what the refusal says)."""
    cases = [
        pytest.param(
            c.dataset, lambda ds, c=c: corrupt(ds, c, ("parquet",)), c.message.split(" where")[0], id=c.name
        )
        for c in TUPLE_CORRUPTIONS
    ]
    for name, change, message, _ in MANIFEST_CORRUPTIONS:
        at_open = message.split("|")[-1].split(" (its")[0]
        cases.append(
            pytest.param("goal", lambda ds, c=change: edit_manifest(ds, c), at_open, id=f"manifest-{name}")
        )
    return cases


@pytest.mark.parametrize("command", ["inspect", "learn", "replay", "convert"])
@pytest.mark.parametrize(("dataset", "damage", "message"), _open_cases())
def test_opening_a_dataset_that_fails_the_checks_is_refused(
    capsys: pytest.CaptureFixture[str],
    copy: Callable[[str], Path],
    tmp_path: Path,
    command: str,
    dataset: str,
    damage: Callable[[Path], None],
    message: str,
) -> None:
    ds = copy(dataset)
    damage(ds)
    files = {n: sha256(ds / n) for n in ("tuples.parquet", "tuples.mcap")}
    err = fails(capsys, *open_command(command, ds, tmp_path))
    assert message in err and "run timbrel verify" in err and str(ds / "tuples.parquet") in err
    assert {n: sha256(ds / n) for n in files} == files  # convert spread nothing


CELLS = {
    "episode": st.integers(0, 5),  # MCAP episode messages hold unsigned ids
    "step": st.integers(-2, 600),
    "state": st.floats(-2.0, 2.0) | st.sampled_from([np.nan, np.inf, -np.inf, -1.2, 0.6, 0.07]),
    "action": st.integers(-128, 127),
    "reward": st.floats(-3.0, 1.0) | st.just(np.nan),
    "next_state": st.floats(-2.0, 2.0) | st.sampled_from([np.nan, -np.inf, 0.5, 0.55]),
    "terminated": st.booleans(),
    "truncated": st.booleans(),
}


@st.composite
def cell_changes(draw: st.DrawFn) -> tuple[str, str, int, int, object]:
    """One cell of one format's copy of the `goal` dataset (318 rows, 2 state variables) set to a value."""
    fmt = draw(st.sampled_from(sorted(STORAGES)))
    column = draw(st.sampled_from(sorted(CELLS)))
    return fmt, column, draw(st.integers(0, 317)), draw(st.integers(0, 1)), draw(CELLS[column])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(change=cell_changes())
def test_any_one_cell_changed_is_found_and_repair_never_keeps_it(
    capsys: pytest.CaptureFixture[str],
    datasets: dict[str, Path],
    tmp_path_factory: pytest.TempPathFactory,
    change: tuple[str, str, int, int, object],
) -> None:
    """Property: whatever one cell of one copy becomes, verify fails in one line, and repair either puts
    back the original tuples in every format or refuses in one line, touching nothing."""
    fmt, column, row, dim, value = change
    ds = tmp_path_factory.mktemp("cell") / "goal"
    shutil.copytree(datasets["goal"], ds)
    good = open_dataset(ds).arrays()
    t = good.copy()
    cells = getattr(t, column)
    before = cells[row, dim] if cells.ndim == 2 else cells[row]
    _at(column, row, value, dim if cells.ndim == 2 else None)(t)
    after = cells[row, dim] if cells.ndim == 2 else cells[row]
    assume(not np.array_equal(before, after, equal_nan=True))
    write_copy(ds, fmt, t)
    fails(capsys, "verify", ds)
    files = {n: sha256(ds / n) for n in ("tuples.parquet", "tuples.mcap")}
    code = cli.main(["verify", "--repair", str(ds)])
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0
    if code == 0:
        assert all(open_dataset(ds).arrays(format=f).equals(good) for f in STORAGES)
    else:
        assert code == 2 and "cannot repair" in err
        assert {n: sha256(ds / n) for n in files} == files


@pytest.mark.parametrize(
    "c", [c for c in TUPLE_CORRUPTIONS if c.name.startswith("file-")], ids=lambda c: c.name
)
def test_inspect_names_a_second_file_whose_metadata_disagrees(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path], c: Corruption
) -> None:
    """inspect summarizes from Parquet but reads every file's metadata (its footer or metadata records)."""
    ds = copy("goal")
    corrupt(ds, c, ("mcap",))
    err = fails(capsys, "inspect", ds)
    assert str(ds / "tuples.mcap") in err and c.message in err and "timbrel verify" in err


def test_a_file_whose_own_metadata_does_not_parse(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    import pyarrow.parquet as pq

    ds = copy("goal")
    good = open_dataset(ds).arrays()
    path = ds / "tuples.parquet"
    table = pq.read_table(path)
    pq.write_table(table.replace_schema_metadata({"timbrel.task": "{not json"}), path)
    m = read_manifest(ds)
    files = {
        **m.files,
        path.name: replace(m.files[path.name], bytes=path.stat().st_size, sha256=sha256(path)),
    }
    write_manifest(ds, replace(m, files=files))
    assert "its timbrel metadata does not parse" in fails(capsys, "verify", ds)
    assert "its timbrel metadata does not parse" in fails(capsys, "inspect", ds)
    assert cli.main(["verify", "--repair", str(ds)]) == 0
    assert all(open_dataset(ds).arrays(format=f).equals(good) for f in STORAGES)


def test_a_meaning_error_from_a_real_subprocess(copy: Callable[[str], Path]) -> None:
    ds = copy("goal")
    corrupt(ds, TUPLE_CORRUPTIONS[0], ("parquet",))
    out = timbrel("inspect", ds)
    assert out.returncode == 2 and "Traceback" not in out.stderr and out.stderr.strip().count("\n") == 0
    assert f"{ds / 'tuples.parquet'}: state x = 5.0 is outside its range" in out.stderr
    assert f"run timbrel verify {ds}" in out.stderr


WRITER_REFUSES = [c for c in TUPLE_CORRUPTIONS if c.dataset == "goal" and c.name in {
    "state-out-of-range", "velocity-out-of-range", "next-state-out-of-range", "bad-action", "negative-action",
    "wrong-reward", "truncated-early", "inf-reward",
}]  # fmt: skip


@pytest.mark.parametrize("c", WRITER_REFUSES, ids=lambda c: c.name)
def test_the_writer_refuses_tuples_that_do_not_fit_their_task(
    datasets: dict[str, Path], tmp_path: Path, c: Corruption
) -> None:
    from pipeline.store import DatasetError, DatasetWriter, RunInfo

    source = open_dataset(datasets["goal"])
    bad = c.change(source.arrays().copy())
    run = RunInfo(source.manifest.task, "bang-bang", {}, 0)
    with DatasetWriter(tmp_path / "ds", run) as w:
        with pytest.raises(DatasetError, match="not written") as refused:
            w.write_episodes(bad)
        assert c.message.split(" where")[0] in str(refused.value)
        w.write_episodes(source.arrays())  # nothing of the refused call was written
    assert open_dataset(tmp_path / "ds").arrays().equals(source.arrays())


def test_append_to_a_dataset_that_fails_the_checks_is_refused(
    capsys: pytest.CaptureFixture[str], copy: Callable[[str], Path]
) -> None:
    ds = copy("random2d")
    corrupt(ds, TUPLE_CORRUPTIONS[5], ("parquet",))  # bad action
    err = fails(capsys, "record", "--episodes", "1", "--seed", "9", "--append", "--quiet", "--out", ds)
    assert "action 7 is not an action of task mc2d-standard" in err and "run timbrel verify" in err
