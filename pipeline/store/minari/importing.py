"""Minari interop, import side: a Minari dataset as a timbrel dataset folder (a source for TIMBREL).

    timbrel import minari:timbrel/random-mc2d-v0 --out datasets/from-minari
    timbrel import minari:mountaincar/random-v0 --task mc2d-standard --out datasets/gym-mc

The task comes from the dataset's `timbrel` metadata (written by `timbrel
export`), else from its env spec when that is one of our Gymnasium ids, else
from `--task`; the observation space must be that task's `Box` (same shape
and bounds, up to float32 rounding) and the action space `Discrete` with as
many actions. Each Minari episode becomes one timbrel episode: tuple t is
`(observations[t], actions[t], rewards[t], observations[t + 1],
terminations[t], truncations[t])`. Observations within float32 rounding of a
bound are set to it; anything else outside the task's ranges, non-finite, or
an episode flag before an episode's last step is refused, naming the episode
and step. An episode whose last step is neither terminated nor truncated (a
collection stopped mid-episode) is marked truncated, and the manifest says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import pipeline
from pipeline import tasks
from pipeline.core import files
from pipeline.store import checks, strict
from pipeline.store.manifest import Manifest, Session, now
from pipeline.store.minari import exporting as minari_io
from pipeline.store.schema import DatasetError, TupleArrays
from pipeline.store.writer import FORMATS, check_out_folder, rewrite
from pipeline.tasks.spec import TaskSpec

ROUNDING = 1e-6
"""Relative slack (of a variable's span) for observations and space bounds: float32 rounding, no more."""


@dataclass(frozen=True)
class ImportConfig:
    """Which Minari dataset to import, as which task, and where."""

    name: str
    """Minari dataset id."""
    out: Path
    """timbrel dataset folder to write."""
    task: str | None = None
    """Task id of the observations; None: from the dataset's timbrel metadata or env spec."""
    root: Path | None = None
    """Minari datasets root; None: Minari's own (`MINARI_DATASETS_PATH` or ~/.minari/datasets)."""
    overwrite: bool = False
    """Replace a dataset already in `out`."""
    formats: tuple[str, ...] = FORMATS
    """timbrel formats to write."""


def import_minari(cfg: ImportConfig) -> tuple[Manifest, list[str]]:
    """Write the Minari dataset as a timbrel dataset; returns its manifest and what was changed."""
    minari_io.require_minari()
    where = f"{minari_io.PREFIX}{cfg.name}"
    folder = minari_io.dataset_folder(cfg.name, cfg.root)
    data = _open(where, folder, cfg.root)
    spec = _task(data, cfg.task, where)
    _check_spaces(data, spec, where)
    tuples, cut = _tuples(data, spec, where, folder / "data")
    _check_content(data, tuples, spec, where)
    changes = [f"episode {e} ended neither terminated nor truncated: marked truncated" for e in cut]
    manifest = _manifest(cfg, data, spec, folder, changes)
    # What a read of the result will check of the manifest (exact JSON types), checked before it exists:
    Manifest.from_dict(json.loads(json.dumps(manifest.to_dict())), Path(f"{where} timbrel metadata"))
    _check_room(cfg.out, cfg.overwrite)
    try:  # an old dataset in `out` stays until the new one is whole
        return rewrite(cfg.out, manifest, tuples, cfg.formats, replace_all=True), changes
    except OSError as exc:
        raise DatasetError(
            f"{exc.filename or cfg.out}: cannot write the dataset ({exc.strerror}); choose another --out"
        ) from None


def _open(where: str, folder: Path, root: Path | None) -> Any:
    from minari import MinariDataset

    data = folder / "data"
    if not (data / "metadata.json").is_file():
        elsewhere = "or pass the right --root" if root is not None else "or set Minari's MINARI_DATASETS_PATH"
        raise DatasetError(
            f"{where}: no Minari dataset at {folder}; export one with timbrel export DATASET --to minari "
            f"--name {where.removeprefix(minari_io.PREFIX)}, {elsewhere}"
        )
    for path in sorted(data.rglob("*")):  # h5py and pyarrow would block on a FIFO forever
        found = files.special_kind(path)
        if found:
            raise DatasetError(
                f"{where}: {path} is {found}, not a Minari data file; export the dataset again"
            )
    try:
        return MinariDataset(data)
    except Exception as exc:  # a foreign file can fail in any way; the user gets one line
        raise DatasetError(f"{where}: cannot read {data} ({type(exc).__name__}: {exc})") from None


def _task(data: Any, task: str | None, where: str) -> TaskSpec:
    """The task the observations belong to, from the metadata, the env spec or `task` (which must agree)."""
    known, how = None, ""
    embedded = data.storage.metadata.get(minari_io.METADATA_KEY)
    env_id = data.env_spec.id if data.env_spec is not None else None
    if isinstance(embedded, dict) and "task" in embedded:
        known, how = strict.read_task(embedded["task"], f"{where} timbrel metadata"), "its timbrel metadata"
        if env_id is not None and env_id != known.gym_id:
            raise DatasetError(
                f"{where}: its timbrel metadata says task {known.id} (Gymnasium id {known.gym_id}) but its "
                f"env spec is {env_id}: the metadata contradicts itself; export the dataset again"
            )
    else:
        known = tasks.as_registered(env_id) if env_id is not None else None
        how = f"its env spec {env_id}"
    if task is None:
        if known is None:
            raise DatasetError(
                f"{where}: does not say which timbrel task its observations belong to (env spec: {env_id}); "
                f"pass --task, one of {', '.join(tasks.SPECS)}"
            )
        return known
    spec = tasks.get_spec(task)
    if known is not None and known != spec:
        raise DatasetError(
            f"{where}: holds task {known.id} (from {how}), not {spec.id}; "
            f"pass --task {known.id} or leave it out"
        )
    return spec


def _check_spaces(data: Any, spec: TaskSpec, where: str) -> None:
    from gymnasium import spaces

    obs, act = data.observation_space, data.action_space
    fits = f"does not fit task {spec.id} ({spec.n_dims} variables {', '.join(spec.variable_names)})"
    if not isinstance(obs, spaces.Box) or obs.shape != (spec.n_dims,):
        raise DatasetError(f"{where}: observation space {obs} {fits}; pass the right --task")
    slack = ROUNDING * (spec.high - spec.low)
    for i, v in enumerate(spec.variables):
        lo, hi = float(obs.low[i]), float(obs.high[i])
        if not (abs(lo - v.low) <= slack[i] and abs(hi - v.high) <= slack[i]):
            raise DatasetError(
                f"{where}: observation {i} spans [{lo:g}, {hi:g}] but {v.name} of task {spec.id} spans "
                f"[{v.low:g}, {v.high:g}]; pass the right --task"
            )
    if not isinstance(act, spaces.Discrete) or int(act.n) != spec.n_actions or int(act.start) != 0:
        raise DatasetError(
            f"{where}: action space {act} does not fit task {spec.id} (Discrete({spec.n_actions}): "
            f"{', '.join(spec.action_names)}); pass the right --task"
        )


def _tuples(data: Any, spec: TaskSpec, where: str, files: Path) -> tuple[TupleArrays, list[int]]:
    """Every episode as tuples (checked), and the episodes that were marked truncated; first, the
    episodes' `PayloadDigest` against the one a timbrel export stored."""
    episodes = _read_episodes(data, where, files)
    digest = minari_io.PayloadDigest()
    for ep in episodes:
        digest.add(ep.observations, ep.actions, ep.rewards, ep.terminations, ep.truncations)
    _check_payload(data, digest.hexdigest(), where, files)
    parts, cut = [], []
    for e, episode in enumerate(episodes):
        t, open_end = _episode(e, episode, spec, f"{where} episode {e}")
        parts.append(t)
        if open_end:
            cut.append(e)
    if not parts:
        raise DatasetError(f"{where}: holds no episode; nothing to import")
    return TupleArrays.concat(parts, spec.n_dims), cut


def _read_episodes(data: Any, where: str, files: Path) -> list[Any]:
    """Minari's episodes, read; a damaged file is a `DatasetError` naming the files."""
    try:
        return list(data.iterate_episodes())
    except Exception as exc:  # h5py and pyarrow fail in their own ways on a damaged file
        raise DatasetError(
            f"{where}: cannot read its episodes from {files} ({type(exc).__name__}: {exc!s:.200}); "
            "the Minari files are damaged: export or download the dataset again"
        ) from None


def _check_payload(data: Any, digest: str, where: str, files: Path) -> None:
    """Refuse episodes that no longer hash to the `PayloadDigest` their timbrel export stored."""
    embedded = data.storage.metadata.get(minari_io.METADATA_KEY)
    expected = embedded.get(minari_io.PAYLOAD_KEY) if isinstance(embedded, dict) else None
    if expected is not None and expected != digest:
        raise DatasetError(
            f"{where}: the episodes in {files} do not match the checksum timbrel export stored with them "
            "(an observation, action, reward or flag changed since); export the dataset again"
        )


def _check_content(data: Any, tuples: TupleArrays, spec: TaskSpec, where: str) -> None:
    """What `timbrel verify` checks of the tuples and of the counts the export stored, before any write:
    an import never writes a dataset that `verify` and `inspect` refuse."""
    problem, index = checks.tuples_problem(tuples, spec)
    if not problem and index is not None:
        embedded = data.storage.metadata.get(minari_io.METADATA_KEY)
        stored = embedded.get("counts") if isinstance(embedded, dict) else None
        own = checks.own_counts(index)
        if isinstance(stored, dict) and {k: stored.get(k) for k in own} != own:
            problem = f"its timbrel metadata counts {stored}, its episodes hold {own}"
    if problem:
        raise DatasetError(
            f"{where}: not imported, {problem}; the Minari dataset does not hold what task {spec.id} "
            "gives (pass the right --task, or export the dataset again)"
        )


def _episode(e: int, episode: Any, spec: TaskSpec, where: str) -> tuple[TupleArrays, bool]:
    n = len(episode.rewards)
    obs = np.asarray(episode.observations, dtype=np.float64)
    actions = np.asarray(episode.actions)
    if n == 0 or obs.shape != (n + 1, spec.n_dims) or actions.shape != (n,):
        raise DatasetError(
            f"{where}: {n} steps with observations of shape {obs.shape} and actions of shape "
            f"{actions.shape}; a Minari episode of n steps has n + 1 observations and n actions"
        )
    obs = _in_ranges(obs, spec, where)
    reward = np.asarray(episode.rewards, dtype=np.float64)
    if not np.isfinite(reward).all():
        raise DatasetError(f"{where} step {int(np.argmin(np.isfinite(reward)))}: reward is not finite")
    bad = (actions != np.round(actions)) | (actions < 0) | (actions >= spec.n_actions)
    if bad.any():
        step = int(np.argmax(bad))
        raise DatasetError(
            f"{where} step {step}: action {actions[step]} is not an action of task {spec.id} "
            f"(0..{spec.n_actions - 1})"
        )
    terminated = np.asarray(episode.terminations, dtype=bool).reshape(n)
    truncated = np.asarray(episode.truncations, dtype=bool).reshape(n).copy()
    early = (terminated | truncated)[:-1]
    if early.any():
        raise DatasetError(f"{where} step {int(np.argmax(early))}: the episode ends before its last step")
    open_end = not (terminated[-1] or truncated[-1])
    truncated[-1] |= open_end
    t = TupleArrays(
        episode=np.full(n, e, np.int32),
        step=np.arange(n, dtype=np.int32),
        state=obs[:-1],
        action=actions.astype(np.int8),
        reward=reward,
        next_state=obs[1:],
        terminated=terminated,
        truncated=truncated,
    )
    return t, open_end


def _in_ranges(obs: np.ndarray, spec: TaskSpec, where: str) -> np.ndarray:
    """`obs` clipped to the task's ranges if within float32 rounding of them, else a `DatasetError`."""
    low, high = spec.low, spec.high
    slack = ROUNDING * (high - low)
    bad = ~np.isfinite(obs) | (obs < low - slack) | (obs > high + slack)
    if bad.any():
        step, var = (int(i) for i in np.argwhere(bad)[0])
        v = spec.variables[var]
        raise DatasetError(
            f"{where} observation {step}: {v.name} = {obs[step, var]} is outside task {spec.id}'s range "
            f"[{v.low:g}, {v.high:g}]; pass the right --task"
        )
    return np.clip(obs, low, high)


def _manifest(cfg: ImportConfig, data: Any, spec: TaskSpec, folder: Path, changes: list[str]) -> Manifest:
    """The manifest of the import: the exported timbrel manifest's agent and sessions when it has them."""
    note = f"{now()} imported by timbrel import from Minari dataset {cfg.name} ({folder})"
    notes = tuple(f"{note}: {c}" for c in changes) or (note,)
    metadata = data.storage.metadata
    env_id = data.env_spec.id if data.env_spec is not None else None
    embedded = metadata.get(minari_io.METADATA_KEY)
    if isinstance(embedded, dict):
        try:
            return Manifest(
                task=spec,
                agent=str(embedded["agent"]),
                sessions=tuple(Session(**s) for s in embedded["sessions"]),
                formats=tuple(cfg.formats),
                created=str(embedded["created"]),
                tool_version=pipeline.__version__,
                notes=(*embedded.get("notes", ()), *notes),
            )
        except (KeyError, TypeError) as exc:
            raise DatasetError(f"{minari_io.PREFIX}{cfg.name}: bad timbrel metadata ({exc!r})") from None
    params = {"minari_dataset": cfg.name, "env_id": env_id}
    return Manifest(
        task=spec,
        agent=str(metadata.get("algorithm_name") or "unknown"),
        sessions=(Session(0, params, 0, now()),),
        formats=tuple(cfg.formats),
        created=now(),
        tool_version=pipeline.__version__,
        notes=(*notes, "the seed of a dataset recorded outside timbrel is unknown: 0 stands for it"),
    )


def _check_room(out: Path, overwrite: bool) -> None:
    """Refuse an `out` that holds a dataset, unless `overwrite`, or other files (`check_out_folder`)."""
    if check_out_folder(Path(out)) and not overwrite:
        raise DatasetError(
            f"{out} already holds a dataset; pass --overwrite to replace it or choose another --out"
        )
