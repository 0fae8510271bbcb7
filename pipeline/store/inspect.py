"""`timbrel inspect`: a summary of a dataset (table or JSON) and a state-space coverage plot."""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core import files
from pipeline.store import checks
from pipeline.store.dataset import Dataset
from pipeline.store.formats.storage import get_storage
from pipeline.store.schema import DatasetError, TupleArrays


@dataclass(frozen=True)
class VariableStats:
    """Range of one state variable over the `state` column."""

    name: str
    min: float
    mean: float
    max: float


@dataclass(frozen=True)
class Summary:
    """What `timbrel inspect` prints."""

    path: str
    task: str
    agent: str
    seeds: list[int]
    formats: list[str]
    episodes: int
    transitions: int
    steps_mean: float
    steps_min: int
    steps_max: int
    goals: int
    actions: dict[str, int]
    """Transitions per action name."""
    variables: list[VariableStats]
    checksums: dict[str, str]
    """`ok` or what is wrong, per data file."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def checksum_status(ds: Dataset) -> dict[str, str]:
    """`ok` or what is wrong, per data file: its size, its SHA-256, and the task, agent and counts its own
    metadata names (the tuples of the file the summary is read from are checked by `Dataset.arrays`)."""
    status = {}
    m = ds.manifest
    for fmt in m.formats:
        path = ds.file(fmt)
        try:
            ds.check_file(fmt)
            problem = checks.meta_problem(get_storage(fmt).meta(path), m, m.counts)
            status[path.name] = f"{path}: {problem}; run timbrel verify {ds.path}" if problem else "ok"
        except DatasetError as exc:
            status[path.name] = str(exc)
    return status


def summarize(ds: Dataset) -> Summary:
    """Every figure is computed from the tuples (the manifest only names things)."""
    checksums = checksum_status(ds)
    good = [f for f in ds.manifest.formats if checksums[ds.file(f).name] == "ok"]
    if not good:
        raise DatasetError(next(iter(checksums.values())))
    t = ds.arrays(format=good[0])
    task = ds.manifest.task
    first = np.flatnonzero(np.diff(t.episode, prepend=-1))
    lengths = np.diff(np.append(first, len(t)))
    counts = np.bincount(t.action.astype(np.int64), minlength=task.n_actions)
    m = ds.manifest
    return Summary(
        path=str(ds.path),
        task=task.id,
        agent=m.agent,
        seeds=list(m.seeds),
        formats=list(m.formats),
        episodes=len(lengths),
        transitions=len(t),
        steps_mean=float(lengths.mean()) if len(lengths) else 0.0,
        steps_min=int(lengths.min()) if len(lengths) else 0,
        steps_max=int(lengths.max()) if len(lengths) else 0,
        goals=int(t.terminated.sum()),
        actions={name: int(c) for name, c in zip(task.action_names, counts, strict=True)},
        variables=[
            VariableStats(v.name, float(col.min()), float(col.mean()), float(col.max()))
            for v, col in zip(task.variables, t.state.T, strict=True)
        ]
        if len(t)
        else [],
        checksums=checksums,
    )


def format_summary(s: Summary) -> str:
    lines = [
        f"dataset      {s.path}",
        f"task         {s.task}",
        f"agent        {s.agent} (seeds {', '.join(map(str, s.seeds))})",
        f"formats      {', '.join(s.formats)}",
        f"episodes     {s.episodes} ({s.goals} reached the goal)",
        f"transitions  {s.transitions}",
        f"steps/ep     mean {s.steps_mean:.1f}, min {s.steps_min}, max {s.steps_max}",
        "actions      " + ", ".join(f"{a} {n}" for a, n in s.actions.items()),
        "",
        f"{'variable':<10} {'min':>12} {'mean':>12} {'max':>12}",
    ]
    lines += [f"{v.name:<10} {v.min:>12.6g} {v.mean:>12.6g} {v.max:>12.6g}" for v in s.variables]
    lines += ["", *(f"checksum     {name}: {status}" for name, status in s.checksums.items())]
    return "\n".join(lines)


def plot_coverage(ds: Dataset, out: Path, max_points: int = 100_000) -> Path:
    """Scatter of the visited states colored by action: one panel per pair of state variables.

    2D tasks give one panel (position vs velocity); 3D tasks give all six pairs.
    More than `max_points` tuples are subsampled (seeded, so the picture is reproducible).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backend_bases import FigureCanvasBase

    out = _plot_file(out, FigureCanvasBase.get_supported_filetypes())  # before the work, not after
    t: TupleArrays = ds.arrays()
    task = ds.manifest.task
    if len(t) > max_points:
        t = t.take(np.sort(np.random.default_rng(0).choice(len(t), max_points, replace=False)))
    pairs = list(itertools.combinations(range(task.n_dims), 2))
    cols = min(3, len(pairs))
    rows = -(-len(pairs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4 * rows), squeeze=False)
    palette = np.asarray(plt.get_cmap("tab10")(np.arange(10)))
    order = np.random.default_rng(1).permutation(len(t))  # no action is drawn on top of all the others
    colors = palette[t.action[order] % len(palette)]
    for ax, (i, j) in zip(axes.flat, pairs, strict=False):
        size = 4.0 if len(t) < 20_000 else 1.5
        ax.scatter(t.state[order, i], t.state[order, j], s=size, alpha=0.5, c=colors, linewidths=0)
        vi, vj = task.variables[i], task.variables[j]
        ax.set(xlim=(vi.low, vi.high), ylim=(vj.low, vj.high), xlabel=vi.name, ylabel=vj.name)
    handles = [
        plt.Line2D([], [], marker="o", linestyle="", color=palette[a % len(palette)], label=name)
        for a, name in enumerate(task.action_names)
    ]
    for ax in axes.flat[len(pairs) :]:
        ax.axis("off")
    axes.flat[0].legend(handles=handles, fontsize=8, loc="upper left")
    m = ds.manifest
    shown = f" ({len(t):,} shown)" if len(t) < m.transitions else ""
    fig.suptitle(
        f"{task.id}, agent {m.agent}: {m.episodes} episodes\n{m.transitions:,} states by action{shown}"
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _plot_file(out: Path, supported: dict[str, str]) -> Path:
    """The file the plot really goes to: matplotlib adds `.png` to a name without a suffix."""
    suffix = out.suffix.lower().removeprefix(".")
    if not suffix:
        out = out.with_name(out.name + ".png")
        suffix = "png"
    found = files.kind(out)
    if found != "a file" and not found.startswith("missing"):  # a FIFO would block the write
        raise DatasetError(f"{out}: {found}, not a file; write the plot elsewhere")
    if suffix not in supported:
        raise DatasetError(
            f"{out}: a plot cannot be written as .{suffix}; name it FILE.png "
            f"(or {', '.join(sorted(supported))})"
        )
    return out
