"""`timbrel experiment transfer`: any pair of tasks as an experiment, its plan, its estimate, its run."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.experiments.estimate import Timing
from pipeline.experiments.pair import (
    MAPPING_FILE,
    PairConfig,
    choose_mapping,
    pair_experiment,
    prepare,
)
from pipeline.experiments.paper import FIG4A
from pipeline.tasks import get_spec

MC2D, HIGH, MC3D = get_spec("mc2d-standard"), get_spec("mc2d-highpower"), get_spec("mc3d")
PAIR = ("--source", "mc2d-standard", "--target", "mc2d-highpower")
TINY = (*PAIR, "--trials", "2", "--episodes", "2", "--source-episodes", "2", "--set", "grid_points=3")
"""The tiny run: 5 conditions x 2 trials x 2 episodes, sources of 2 episodes, a 3-point grid."""


def test_the_five_conditions() -> None:
    exp = pair_experiment(
        PairConfig("mc2d-standard", "mc2d-highpower", 5, 7, options={"breadth": "0.3"}), None
    )
    by_label = {c.label: c for c in exp.conditions}
    assert list(by_label) == [
        "No transfer",
        "TIMBREL from 5 mc2d-standard episodes",
        "TIMBREL from 5 mc2d-standard episodes, guard",
        "Sarsa",
        "Random",
    ]
    assert (
        exp.baseline == "No transfer"
        and exp.trials == 12
        and exp.name == "transfer-mc2d-standard-to-mc2d-highpower"
    )
    assert {c.episodes for c in exp.conditions} == {7}
    paper, guarded = exp.conditions[1], exp.conditions[2]
    assert paper.options == {"breadth": "0.3", "transfer_guard": "none"}
    assert guarded.fingerprint()["guard"] == "on" and "guard" not in paper.fingerprint()
    assert paper.source == guarded.source and paper.source is not None and paper.source.episodes == 5
    assert exp.conditions[0].source is None and exp.conditions[0].options == {"breadth": "0.3"}
    assert exp.conditions[3].options == {} and exp.conditions[4].agent == "random"


def test_the_papers_pair_is_the_papers_trials() -> None:
    """With the built-in mapping, mc2d-standard -> mc3d at the paper's sizes are Figure 4a's conditions
    (but for nothing): their finished trials in the same results folder are reused."""
    exp = pair_experiment(PairConfig("mc2d-standard", "mc3d"), None)
    ours = [c.fingerprint() for c in exp.conditions[:2]]
    assert ours == [c.fingerprint() for c in FIG4A.conditions]


def test_the_mapping_file_built_in_identity_or_none(tmp_path: Path) -> None:
    assert choose_mapping(MC2D, MC3D, None).text is None  # built-in: named by no file
    identity = choose_mapping(MC2D, HIGH, None)
    assert identity.origin == "identity" and identity.text is not None and 'x_dot = "x_dot"' in identity.text
    with pytest.raises(
        ValueError, match=r"no built-in mapping from task 'mc3d' to task 'mc2d-standard'.*--mapping"
    ):
        choose_mapping(MC3D, MC2D, None)
    swapped = tmp_path / "swapped.toml"
    swapped.write_text(identity.text.replace('left = "left"', 'left = "right"'))
    assert choose_mapping(MC2D, HIGH, swapped).text == swapped.read_text()
    with pytest.raises(ValueError, match="transfer_guard"):
        PairConfig("mc2d-standard", "mc3d", options={"transfer_guard": "on"})
    with pytest.raises(ValueError, match="unknown Fitted R-MAX option"):
        pair_experiment(PairConfig("mc2d-standard", "mc3d", options={"bredth": "1"}), None)


def test_the_estimate_scales_episode_times() -> None:
    timing = Timing(cpu=6.0, wall=12.0, episodes=(4.0, 2.0, 4.0))  # 2 s of set-up; CPU is half the wall
    assert timing.extrapolate(3) == pytest.approx(6.0)
    assert timing.extrapolate(1) == pytest.approx((2 + 4) / 2)
    assert timing.extrapolate(101) == pytest.approx((2 + 4 + 100 * 3) / 2)
    assert Timing(1.0, 1.0, (1.0,)).extrapolate(10) == pytest.approx(10.0)


def test_a_dry_run_prints_the_plan_and_the_estimate_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "results"
    assert (
        cli.main(["experiment", "transfer", *TINY, "--out", str(out), "--dry-run", "--timing-episodes", "1"])
        == 0
    )
    text = capsys.readouterr().out
    assert "mapping: identity" in text
    assert "TIMBREL from 2 mc2d-standard episodes, guard (fitted-rmax on mc2d-highpower, 2 episodes, " in text
    assert "Random (random on mc2d-highpower, 2 episodes): 2 to run (seeds 0, 1), 0 finished; ~" in text
    assert "estimate: ~" in text and "of CPU for 10 trial(s)" in text and "first 1 episode(s)" in text
    assert not out.exists()


def test_a_tiny_run_writes_the_report_and_resumes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "results"
    args = ["experiment", "transfer", *TINY, "--out", str(out), "--workers", "1", "--quiet"]
    assert cli.main([*args, "--timing-episodes", "0"]) == 0
    folder = out / "transfer-mc2d-standard-to-mc2d-highpower"
    for name in ("report.md", "curves.png", "ttests.csv", "success.csv", "wall_time.csv", MAPPING_FILE):
        assert (folder / name).stat().st_size > 0
    report = (folder / "report.md").read_text()
    assert (
        "`timbrel experiment transfer --source mc2d-standard --target mc2d-highpower --source-episodes 2"
        in report
    )
    assert "| Sarsa | sarsa | mc2d-highpower | none | 2 | 2 |" in report
    assert (
        "| TIMBREL from 2 mc2d-standard episodes, guard | fitted-rmax | mc2d-highpower | 2 mc2d-standard"
        in report
    )
    ttests = (folder / "ttests.csv").read_text()
    assert "Random,No transfer," in ttests and "TIMBREL from 2 mc2d-standard episodes,No transfer," in ttests
    assert len(list(folder.glob("*/trial-0[01].json"))) == 10
    assert len(list((out / "sources").glob("*/seed-*/.complete"))) == 2  # one source per seed, shared
    starts = {p: p.read_text() for p in folder.rglob("*.starts")}
    capsys.readouterr()

    assert cli.main(args) == 0  # resumed: nothing to run, so no timing run either
    text = capsys.readouterr().out
    assert "10 of 10 trials already finished" in text and "none to run, 2 finished" in text
    assert "estimate" not in text
    assert {p: p.read_text() for p in folder.rglob("*.starts")} == starts

    (folder / "random" / "trial-01.json").unlink()  # a trial to run again: estimated from the finished one
    files = sorted(out.rglob("*"))
    assert cli.main([*args, "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "Random (random on mc2d-highpower, 2 episodes): 1 to run (seeds 1), 1 finished; ~" in text
    assert "CPU a trial (the mean of its finished trials)" in text and "from the mean wall time" in text
    assert sorted(out.rglob("*")) == files

    swapped = tmp_path / "swapped.toml"
    swapped.write_text((folder / MAPPING_FILE).read_text().replace('left = "left"', 'left = "right"'))
    assert cli.main([*args, "--mapping", str(swapped)]) == 2
    assert "transfer through this mapping, not" in capsys.readouterr().err


def test_prepare_keeps_the_mapping_only_when_it_writes(tmp_path: Path) -> None:
    cfg = PairConfig("mc2d-standard", "mc2d-highpower")
    exp, _ = prepare(cfg, tmp_path, write=False)
    assert not tmp_path.joinpath(exp.name).exists()
    kept = tmp_path.resolve() / exp.name / MAPPING_FILE
    assert exp.conditions[1].mapping == kept and exp.conditions[0].mapping is None
    prepare(cfg, tmp_path)
    assert kept.is_file()
    exp, _ = prepare(dataclasses.replace(cfg, source_episodes=3), tmp_path)  # same mapping: fine
    assert exp.conditions[2].mapping == kept


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["experiment", "fig4a", "--source", "mc2d-standard"],
            "--source: only for `timbrel experiment transfer`",
        ),
        (["experiment", "transfer", "--source", "mc2d-standard"], "needs --target TASK"),
        (["experiment", "transfer", "--source", "mc2d-standard", "--target", "nope"], "unknown task 'nope'"),
    ],
)
def test_refused_command_lines(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
