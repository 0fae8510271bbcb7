"""Every store command as a subprocess with a tiny budget, and `inspect --json` against numbers of our own."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from pipeline.store import open_dataset
from tests.conftest import timbrel


def test_record_inspect_plot_verify(tmp_path: Path) -> None:
    out = tmp_path / "bb"
    rec = timbrel(
        "record", "--task", "mc3d", "--agent", "bang-bang", "--episodes", "2", "--seed", "4", "--out", out
    )
    assert rec.returncode == 0, rec.stderr
    assert "2 episodes" in rec.stdout and rec.stderr == ""  # no progress bar when piped
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "tuples.mcap", "tuples.parquet"]

    png = tmp_path / "coverage.png"
    shown = timbrel("inspect", out, "--plot", png)
    assert shown.returncode == 0, shown.stderr
    for word in ("mc3d", "bang-bang", "episodes", "x_dot", "y_dot", "north", "tuples.mcap: ok"):
        assert word in shown.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000

    checked = timbrel("verify", out)
    assert checked.returncode == 0, checked.stderr
    assert checked.stdout.count("ok") == 4 and "FAIL" not in checked.stdout


def test_record_one_format_then_convert_and_append(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    base = ["record", "--task", "mc2d-highpower", "--agent", "bang-bang", "--episodes", "2", "--quiet"]
    assert timbrel(*base, "--format", "mcap", "--out", out).returncode == 0
    assert not (out / "tuples.parquet").exists()
    conv = timbrel("convert", out, "--to", "parquet")
    assert conv.returncode == 0, conv.stderr
    ds = open_dataset(out)
    assert ds.manifest.formats == ("parquet", "mcap")
    assert ds.arrays(format="parquet").equals(ds.arrays(format="mcap"))
    more = timbrel(*base, "--seed", "1", "--append", "--out", out)
    assert more.returncode == 0, more.stderr
    assert open_dataset(out).manifest.episodes == 4
    assert timbrel("verify", out).returncode == 0


def test_verify_fails_on_disagreeing_episode_counts(tmp_path: Path, datasets: dict[str, Path]) -> None:
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(datasets["goal"], ds)
    manifest = json.loads((ds / "manifest.json").read_text())
    manifest["episode_lengths"][0] += 1  # same total, so only the per-episode check can see it
    manifest["episode_lengths"][1] -= 1
    (ds / "manifest.json").write_text(json.dumps(manifest))
    out = timbrel("verify", ds)
    assert out.returncode == 2 and "lengths differ from the manifest" in out.stderr
    assert "FAIL" in out.stdout
    fixed = timbrel("verify", "--repair", ds)
    assert fixed.returncode == 0, fixed.stderr
    assert json.loads((ds / "manifest.json").read_text())["episode_lengths"] == [
        int(n) for n in np.bincount(open_dataset(ds).arrays().episode)
    ]


def test_inspect_json_equals_numbers_computed_from_the_file(datasets: dict[str, Path]) -> None:
    path = datasets["goal"]
    out = timbrel("inspect", path, "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    table = pq.read_table(path / "tuples.parquet")  # independent of our reader
    episode = table.column("episode").to_numpy()
    action = table.column("action").to_numpy()
    state = np.stack(table.column("state").to_pylist())
    lengths = np.unique(episode, return_counts=True)[1]
    assert summary["task"] == "mc2d-highpower" and summary["agent"] == "bang-bang"
    assert summary["episodes"] == len(lengths) == 3
    assert summary["transitions"] == len(episode)
    assert summary["steps_mean"] == lengths.mean()
    assert (summary["steps_min"], summary["steps_max"]) == (lengths.min(), lengths.max())
    assert summary["goals"] == sum(table.column("terminated").to_pylist())
    assert summary["actions"] == {
        name: int((action == i).sum()) for i, name in enumerate(["left", "neutral", "right"])
    }
    for i, v in enumerate(summary["variables"]):
        assert (v["min"], v["max"]) == (state[:, i].min(), state[:, i].max())
        assert np.isclose(v["mean"], state[:, i].mean(), rtol=1e-12)
    assert set(summary["checksums"].values()) == {"ok"}


def test_bench_store_quick_runs() -> None:
    out = timbrel("bench", "store", "--quick")
    assert out.returncode == 0, out.stderr
    for what in ("parquet write", "parquet read", "mcap write", "mcap read"):
        assert what in out.stdout
    assert "goal >= 0.8" in out.stdout and "goal >= 0.7" in out.stdout


def test_help_explains_every_store_command() -> None:
    for command in ("record", "inspect", "convert", "verify"):
        out = timbrel(command, "--help")
        assert out.returncode == 0 and "usage: timbrel" in out.stdout
    assert "--repair" in timbrel("verify", "--help").stdout
