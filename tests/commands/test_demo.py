"""`timbrel demo`'s plan: the `original` preset, both conditions of a seed side by side, one recording."""

from __future__ import annotations

from pathlib import Path

from pipeline.commands.demo import DemoConfig, _runs


def test_the_demo_runs_the_original_preset_with_and_without_transfer_seed_by_seed(tmp_path: Path) -> None:
    cfg = DemoConfig(out=tmp_path, seeds=(0, 1), options={"grid_points": 5}, progress=False)
    runs = _runs(cfg, tmp_path / "source")
    assert [(name, run.seed) for name, run in runs] == [
        ("no transfer", 0), ("TIMBREL", 0), ("no transfer", 1), ("TIMBREL", 1),
    ]  # fmt: skip
    assert all(run.options == {"preset": "original", "grid_points": 5} for _, run in runs)
    assert [run.source for _, run in runs] == [None, tmp_path / "source"] * 2
    assert [run.rerun for _, run in runs] == [None, tmp_path / "timbrel.rrd", None, None]
    assert cfg.target_episodes == 20 and cfg.workers == 2  # where TIMBREL visibly helps, on two processes
