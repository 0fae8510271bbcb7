"""Minari interop: `timbrel export --to minari`, `timbrel import minari:NAME`, `learn --source minari:NAME`.

Minari reads its datasets root from `MINARI_DATASETS_PATH` (timbrel never does): the tests set it to a
temporary folder for `minari.load_dataset` and for datasets made with Minari's own API, and pass `--root`
to timbrel.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import cli, tasks
from pipeline.commands.record import RecordConfig, record
from pipeline.store import open_dataset
from pipeline.store.manifest import read_manifest, write_manifest
from pipeline.store.verify import verify

MAPPING = Path(tasks.__file__).parent.parent / "transfer" / "mappings" / "mc2d-standard_to_mc3d.toml"


@pytest.fixture(scope="module")
def random3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The brief's dataset: 3 episodes of mc2d-standard by the random agent."""
    out = tmp_path_factory.mktemp("minari") / "random3"
    record(RecordConfig(out=out, task="mc2d-standard", agent="random", episodes=3, seed=0, progress=False))
    return out


@pytest.fixture
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A Minari datasets root of this test, where `minari.load_dataset` and Minari's writers look."""
    folder = tmp_path / "minari-root"
    folder.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(folder))
    return folder


def ok(*args: str | Path) -> None:
    code = cli.main([str(a) for a in args])
    assert code == 0


def fails(capsys: pytest.CaptureFixture[str], *args: str | Path) -> str:
    """Run the CLI in-process; it must exit 2 with exactly one line on stderr and no traceback."""
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.count("\n") == 0 and "Traceback" not in err, err
    return err


def export(folder: Path, name: str, root: Path, data_format: str) -> None:
    ok("export", folder, "--to", "minari", "--name", name, "--root", root, "--data-format", data_format)


def pick(name: str, random3: Path, datasets: dict[str, Path]) -> Path:
    return random3 if name == "random3" else datasets[name]


@pytest.mark.parametrize("data_format", ["hdf5", "arrow"])
@pytest.mark.parametrize("name", ["random3", "goal", "random3d"])
def test_minari_reads_the_export_with_the_tasks_spaces_and_every_tuple(
    root: Path, random3: Path, datasets: dict[str, Path], name: str, data_format: str
) -> None:
    folder = pick(name, random3, datasets)
    export(folder, f"tests/{name}-v0", root, data_format)
    ds = open_dataset(folder)
    task, t = ds.manifest.task, ds.arrays()
    data = minari.load_dataset(f"tests/{name}-v0")
    assert data.observation_space == gym.spaces.Box(task.low, task.high, dtype=np.float64)
    assert data.action_space == gym.spaces.Discrete(task.n_actions)
    assert data.env_spec.id == task.gym_id and data.recover_environment().unwrapped.spec.id == task.gym_id
    assert (data.total_episodes, data.total_steps) == (ds.manifest.episodes, ds.manifest.transitions)
    index = ds.episodes
    for e, episode in enumerate(data.iterate_episodes()):
        rows = slice(int(index.first_row[e]), int(index.first_row[e] + index.length[e]))
        assert np.array_equal(episode.observations[:-1], t.state[rows])
        assert np.array_equal(episode.observations[1:], t.next_state[rows])
        assert np.array_equal(episode.actions, t.action[rows])
        assert np.array_equal(episode.rewards, t.reward[rows])
        assert np.array_equal(episode.terminations, t.terminated[rows])
        assert np.array_equal(episode.truncations, t.truncated[rows])
    goals = [bool(ep.terminations[-1]) for ep in data.iterate_episodes()]
    assert goals == list(ds.manifest.episode_goals)
    assert data.storage.metadata["timbrel"]["agent"] == ds.manifest.agent


def test_goal_episodes_arrive_terminated_and_step_limits_truncated(
    root: Path, random3: Path, datasets: dict[str, Path]
) -> None:
    ok("export", datasets["goal"], "--to", "minari", "--root", root, "--name", "tests/goal-v0")
    ok("export", random3, "--to", "minari", "--root", root, "--name", "tests/random-v0")
    goal, limit = minari.load_dataset("tests/goal-v0"), minari.load_dataset("tests/random-v0")
    assert all(ep.terminations[-1] and not ep.truncations[-1] for ep in goal.iterate_episodes())
    assert all(ep.truncations[-1] and len(ep) == 500 for ep in limit.iterate_episodes())


@pytest.mark.parametrize("data_format", ["hdf5", "arrow"])
@pytest.mark.parametrize("name", ["random3", "goal", "random3d"])
def test_import_gives_back_the_exported_tuples_and_manifest(
    tmp_path: Path, root: Path, random3: Path, datasets: dict[str, Path], name: str, data_format: str
) -> None:
    folder = pick(name, random3, datasets)
    export(folder, f"tests/{name}-v0", root, data_format)
    back = tmp_path / "back"
    ok("import", f"minari:tests/{name}-v0", "--root", root, "--out", back)
    a, b = open_dataset(folder), open_dataset(back)
    assert b.arrays().equals(a.arrays())  # every column, dtype and value, in order
    assert b.arrays(format="mcap").equals(a.arrays())
    assert (b.manifest.task, b.manifest.agent, b.manifest.sessions) == (
        a.manifest.task,
        a.manifest.agent,
        a.manifest.sessions,
    )
    assert b.manifest.episode_lengths == a.manifest.episode_lengths
    assert "imported by timbrel import from Minari dataset" in b.manifest.notes[-1]
    assert all(c.ok for c in verify(back))


def test_default_name_and_overwrite(root: Path, random3: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ok("export", random3, "--to", "minari", "--root", root)
    assert "minari.load_dataset('timbrel/random3-v0')" in capsys.readouterr().out
    err = fails(capsys, "export", random3, "--to", "minari", "--root", root)
    assert "timbrel/random3-v0 already exists" in err and "--overwrite" in err
    ok("export", random3, "--to", "minari", "--root", root, "--overwrite")
    assert sorted(minari.list_local_datasets()) == ["timbrel/random3-v0"]  # no temporary folder left behind
    assert (root / "timbrel" / "namespace_metadata.json").is_file()


def test_a_relative_root_works(tmp_path: Path, random3: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    ok("export", random3, "--to", "minari", "--root", "rel", "--name", "tests/rel-v0")
    ok("import", "minari:tests/rel-v0", "--root", "rel", "--out", "back")
    assert open_dataset(tmp_path / "back").arrays().equals(open_dataset(random3).arrays())


def test_learn_from_a_minari_source_equals_learn_from_the_folder(
    tmp_path: Path, root: Path, random3: Path
) -> None:
    """The commands a user runs (in-process; the subprocess is test_timbrel_reads_no_minari_setting_itself's
    point): export to Minari's root by its variable, then TIMBREL on mc3d from the Minari dataset."""
    ok("export", random3, "--to", "minari", "--name", "tests/source-v0")
    small = ("--set", "grid_points=3", "--set", "plan_every=100")
    runs = {}
    for label, source in (("minari", "minari:tests/source-v0"), ("folder", str(random3))):
        out = tmp_path / label
        args = ("learn", "--task", "mc3d", "--episodes", "1", "--source", source, "--mapping", MAPPING)
        ok(*args, "--out", out, "--quiet", *small)
        runs[label] = pq.read_table(out / "episodes.parquet").drop(["seconds"]).to_pylist()
    assert runs["minari"] == runs["folder"]
    assert runs["minari"][0]["source_rows"] > 0  # the Minari tuples filled in models
    imported = open_dataset(tmp_path / "minari" / "minari-source")
    assert imported.arrays().equals(open_dataset(random3).arrays())


# --- a dataset recorded elsewhere, with Minari's own API ----------------------------------------------


def foreign(
    name: str, episodes: list[dict[str, np.ndarray]], env: str | None = None, **spaces: gym.Space
) -> None:
    """A Minari dataset written by Minari's `create_dataset_from_buffers` (no timbrel metadata)."""
    from minari.data_collector import EpisodeBuffer

    buffers = [EpisodeBuffer(infos={}, **e) for e in episodes]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Minari's reminders to name an author, a permalink, ...
        minari.create_dataset_from_buffers(name, buffers, env=env, algorithm_name="random", **spaces)


def gym_mountain_car(steps: tuple[int, ...], seed: int = 0) -> list[dict[str, np.ndarray]]:
    """Episodes of Gymnasium's MountainCar-v0 (float32, the mc2d ranges), cut after `steps` steps."""
    env = gym.make("MountainCar-v0")
    env.action_space.seed(seed)
    episodes = []
    for k, n in enumerate(steps):
        obs = [env.reset(seed=seed + k)[0]]
        acts, rews, terms, truncs = [], [], [], []
        for _ in range(n):
            a = int(env.action_space.sample())
            o, r, term, trunc, _ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(r)
            terms.append(term)
            truncs.append(trunc)
            if term or trunc:
                break
        episodes.append(
            {"observations": np.array(obs), "actions": np.array(acts), "rewards": np.array(rews),
             "terminations": np.array(terms), "truncations": np.array(truncs)}
        )  # fmt: skip
    return episodes


def test_a_gymnasium_mountain_car_dataset_imports_with_task(
    tmp_path: Path, root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    episodes = gym_mountain_car((1000, 40))  # one ends at the 200-step limit, one is cut at 40 steps
    foreign("gym/mountaincar-v0", episodes, env="MountainCar-v0")
    err = fails(
        capsys, "import", "minari:gym/mountaincar-v0", "--task", "mc2d-standard", "--out", tmp_path / "x"
    )
    assert "holds task gym-mountaincar (from its env spec MountainCar-v0), not mc2d-standard" in err
    out = tmp_path / "gym"
    ok("import", "minari:gym/mountaincar-v0", "--out", out)  # the env spec names the built-in task
    assert "episode 1 ended neither terminated nor truncated: marked truncated" in capsys.readouterr().err
    ds = open_dataset(out)
    t = ds.arrays()
    assert ds.manifest.episode_lengths == (200, 40) and ds.manifest.agent == "random"
    states = np.concatenate([e["observations"][:-1] for e in episodes]).astype(np.float64)
    spec = tasks.get_spec("gym-mountaincar")
    assert ds.manifest.task == spec
    assert np.array_equal(t.state, np.clip(states, spec.low, spec.high))  # float32 values, nothing else
    assert np.array_equal(t.action, np.concatenate([e["actions"] for e in episodes]))
    assert t.truncated[[199, 239]].all() and not t.terminated.any()
    assert any("marked truncated" in n for n in ds.manifest.notes)
    assert all(c.ok for c in verify(out))


# --- bad inputs: one line, exit 2, no traceback ---------------------------------------------------------


def episode(obs: list[list[float]], actions: list[int], last: str = "truncations") -> dict[str, np.ndarray]:
    n = len(actions)
    flags = {"terminations": np.zeros(n, bool), "truncations": np.zeros(n, bool)}
    flags[last][-1] = True
    return {"observations": np.array(obs), "actions": np.array(actions), "rewards": -np.ones(n), **flags}


def mc2d(*episodes: dict[str, np.ndarray], actions: int = 3) -> Callable[[], None]:
    """Make `bad/case-v0`: the mc2d Box (float64) and `actions` actions, no env spec."""
    box = gym.spaces.Box(np.array([-1.2, -0.07]), np.array([0.6, 0.07]), dtype=np.float64)
    return lambda: foreign(
        "bad/case-v0", list(episodes), observation_space=box, action_space=gym.spaces.Discrete(actions)
    )


ENDS_EARLY = {**episode([[0, 0]] * 3, [0, 1]), "terminations": np.array([True, False])}
FOREIGN: dict[str, tuple[Callable[[], None], tuple[str, ...], str]] = {
    # case: (make the Minari dataset `bad/case-v0`, extra import arguments, text the error must hold)
    "3d task on 2d observations": (
        lambda: foreign("bad/case-v0", gym_mountain_car((5,)), env="MountainCar-v0"),
        ("--task", "mc3d"),
        "holds task gym-mountaincar (from its env spec MountainCar-v0), not mc3d",
    ),
    "bounds of another task": (
        lambda: foreign("bad/case-v0", [episode([[0, 0, 0, 0]] * 3, [0, 1])], env="CartPole-v0"),
        ("--task", "mc3d"),
        "observation 0 spans [-4.8, 4.8] but x of task mc3d spans [-1.2, 0.6]",
    ),
    "five actions for three": (
        mc2d(episode([[0, 0]] * 3, [4, 1]), actions=5),
        ("--task", "mc2d-standard"),
        "action space Discrete(5) does not fit task mc2d-standard",
    ),
    "a position out of range": (
        mc2d(episode([[0, 0], [0.9, 0], [0, 0]], [0, 1])),
        ("--task", "mc2d-standard"),
        "episode 0 observation 1: x = 0.9 is outside task mc2d-standard's range [-1.2, 0.6]",
    ),
    "a NaN": (
        mc2d(episode([[0, 0], [0, np.nan], [0, 0]], [0, 1])),
        ("--task", "mc2d-standard"),
        "x_dot = nan is outside",
    ),
    "an action index out of range": (
        mc2d(episode([[0, 0]] * 3, [0, 7])),
        ("--task", "mc2d-standard"),
        "step 1: action 7 is not an action of task mc2d-standard (0..2)",
    ),
    "an end before the last step": (
        mc2d(ENDS_EARLY),
        ("--task", "mc2d-standard"),
        "episode 0 step 0: the episode ends before its last step",
    ),
}


@pytest.mark.parametrize("case", list(FOREIGN))
def test_a_foreign_dataset_that_does_not_fit_the_task_is_refused(
    tmp_path: Path, root: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    make, extra, expected = FOREIGN[case]
    make()
    out = tmp_path / "out"
    err = fails(capsys, "import", "minari:bad/case-v0", "--out", out, *extra)
    assert err.startswith("timbrel import: error: minari:bad/case-v0") and expected in err, err
    assert not (out / "manifest.json").exists()


def test_bad_import_arguments(
    tmp_path: Path, root: Path, random3: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    err = fails(capsys, "import", "minari:tests/none-v0", "--out", out)
    assert f"no Minari dataset at {root / 'tests' / 'none-v0'}" in err and "timbrel export" in err
    assert "name the Minari dataset as minari:NAME" in fails(capsys, "import", "tests/none-v0", "--out", out)
    assert "is not a Minari dataset name" in fails(capsys, "import", "minari:noversion", "--out", out)
    ok("export", random3, "--to", "minari", "--name", "tests/r-v0")
    err = fails(capsys, "import", "minari:tests/r-v0", "--task", "mc3d", "--out", out)
    assert "holds task mc2d-standard (from its timbrel metadata), not mc3d" in err
    ok("import", "minari:tests/r-v0", "--out", out)
    assert "already holds a dataset; pass --overwrite" in fails(
        capsys, "import", "minari:tests/r-v0", "--out", out
    )
    ok("import", "minari:tests/r-v0", "--out", out, "--overwrite")
    (tmp_path / "file").write_text("")
    err = fails(capsys, "import", "minari:tests/r-v0", "--out", tmp_path / "file")
    assert f"{tmp_path / 'file'}: exists and is not a folder" in err
    (root / "tests" / "r-v0" / "data" / "metadata.json").write_text("{not json")
    assert "cannot read" in fails(capsys, "import", "minari:tests/r-v0", "--out", tmp_path / "o2")
    err = fails(
        capsys,
        "learn",
        "--task",
        "mc3d",
        "--episodes",
        "1",
        "--source",
        "minari:tests/none-v0",
        "--out",
        tmp_path / "l",
    )
    assert "no Minari dataset" in err  # fmt: skip


def test_bad_export_arguments(
    tmp_path: Path, root: Path, copy: Callable[[str], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    ds = copy("random2d")
    assert "is not a Minari dataset name" in fails(capsys, "export", ds, "--to", "minari", "--name", "x")
    (root / "tests" / "taken-v0").mkdir(parents=True)
    (root / "tests" / "taken-v0" / "notes.txt").write_text("mine")
    err = fails(capsys, "export", ds, "--to", "minari", "--name", "tests/taken-v0", "--overwrite")
    assert "exists and is not a Minari dataset" in err
    assert (root / "tests" / "taken-v0" / "notes.txt").read_text() == "mine"  # never deleted
    parquet = ds / "tuples.parquet"
    parquet.write_bytes(parquet.read_bytes()[:-100])
    err = fails(capsys, "export", ds, "--to", "minari", "--name", "tests/bad-v0")
    assert f"{ds}: not exported, it fails timbrel's checks" in err and f"run timbrel verify {ds}" in err
    assert not (root / "tests" / "bad-v0").exists()
    err = fails(capsys, "export", tmp_path / "nowhere", "--to", "minari")
    assert "no such dataset folder" in err
    crashed = copy("random3d")
    write_manifest(crashed, replace(read_manifest(crashed), complete=False))  # as a kill -9 leaves it
    err = fails(capsys, "export", crashed, "--to", "minari", "--name", "tests/crashed-v0")
    assert f"{crashed}: incomplete dataset" in err and "verify --repair" in err
    assert not (root / "tests" / "crashed-v0").exists()
    (tmp_path / "file").write_text("")
    err = fails(capsys, "export", copy("goal"), "--to", "minari", "--root", tmp_path / "file")
    assert f"{tmp_path / 'file'}" in err and "cannot write the Minari dataset" in err


def test_without_minari_the_commands_say_how_to_install_it(
    tmp_path: Path,
    datasets: dict[str, Path],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "minari", None)  # `import minari` raises ImportError
    for args in (
        ("export", datasets["goal"], "--to", "minari"),
        ("import", "minari:a/b-v0", "--out", tmp_path),
    ):
        assert "pip install 'timbrel[minari]'" in fails(capsys, *args)


def test_timbrel_reads_no_minari_setting_itself(tmp_path: Path, random3: Path) -> None:
    """With --root, the environment variable plays no part: the dataset goes under --root."""
    env = {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "elsewhere")}
    args = ["export", str(random3), "--to", "minari", "--root", str(tmp_path / "r")]
    done = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "r" / "timbrel" / "random3-v0" / "data" / "metadata.json").is_file()
    assert not (tmp_path / "elsewhere" / "timbrel").exists()
