# ruff: noqa: E501
"""Draw docs/dataflow.png, the README's picture of how data flows through timbrel.

    python docs/make_dataflow.py   # rewrites docs/dataflow.png

Each box is a stage: what it does, the command that runs it and the package
that holds it. Run it again after changing a stage's name or command.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

OUT = Path(__file__).with_name("dataflow.png")
W, H = 3.0, 1.75
"""Box width and height, in axes units."""

# fmt: off
STAGES = [
    # (x, y of the box's centre, title, what it does, command, package)
    (2.0, 4.2, "tasks", "the source and target tasks\n(Mountain Car 2D, 3D) as TaskSpecs", "timbrel tasks", "pipeline/tasks"),
    (6.0, 4.2, "record", "Fitted R-MAX learns the source;\n(s, a, r, s') as MCAP + Parquet", "timbrel record", "pipeline/store"),
    (10.0, 4.2, "map, translate, index", "inter-task mapping χ;\nlazy k-d trees over the source", "learn --source", "pipeline/transfer"),
    (10.0, 1.4, "Fitted R-MAX on the target", "own instances first,\nsource ones where they fall short", "timbrel learn", "pipeline/agents"),
    (6.0, 1.4, "tables and reports", "episodes.parquet per run;\ncurves, t-tests, report.md", "timbrel experiment", "pipeline/experiments, analysis"),
    (2.0, 1.4, "replay", "every run or dataset\nin the rerun viewer", "timbrel replay", "replay/"),
]
FLOW = [(0, 1, "source task"), (1, 2, "dataset"), (2, 3, "translated\ninstances"), (3, 4, "episodes"), (4, 5, ".rrd")]
# fmt: on


def box(ax: plt.Axes, x: float, y: float, title: str, what: str, command: str, package: str) -> None:
    ax.add_patch(
        FancyBboxPatch(
            (x - W / 2, y - H / 2), W, H, boxstyle="round,pad=0.04,rounding_size=0.15",
            facecolor="#eef3fa", edgecolor="#3d5a80", linewidth=1.4,
        )
    )  # fmt: skip
    ax.text(x, y + 0.6, title, ha="center", va="center", fontsize=11, weight="bold", color="#1d3557")
    ax.text(x, y + 0.13, what, ha="center", va="center", fontsize=8.2, color="#222222", linespacing=1.25)
    ax.text(x, y - 0.37, command, ha="center", va="center", fontsize=7.6, family="monospace", color="#3d5a80")
    ax.text(x, y - 0.64, package, ha="center", va="center", fontsize=7.4, family="monospace", color="#777777")


def arrow(ax: plt.Axes, a: tuple[float, float], b: tuple[float, float], label: str) -> None:
    (xa, ya), (xb, yb) = a, b
    if ya == yb:  # along a row: from the edge of one box to the edge of the next
        sign = 1 if xb > xa else -1
        start, end = (xa + sign * W / 2, ya), (xb - sign * W / 2, yb)
        where, align = ((xa + xb) / 2, ya + 0.22), "center"
    else:  # down the right-hand side
        start, end = (xa, ya - H / 2), (xb, yb + H / 2)
        where, align = (xa + 0.15, (ya + yb) / 2), "left"
    ax.add_patch(
        FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=16, linewidth=1.6, color="#e07a5f")
    )
    ax.text(*where, label, ha=align, va="center", fontsize=7.6, color="#9c4a33", style="italic")


def main() -> Path:
    fig, ax = plt.subplots(figsize=(10.5, 4.4), dpi=110)
    ax.set_xlim(0.2, 11.8)
    ax.set_ylim(0.3, 5.3)
    ax.set_title("How data flows through timbrel", fontsize=12, color="#1d3557")
    ax.axis("off")
    for stage in STAGES:
        box(ax, *stage)
    for i, j, label in FLOW:
        arrow(ax, STAGES[i][:2], STAGES[j][:2], label)
    fig.tight_layout()
    fig.savefig(OUT)
    plt.close(fig)
    return OUT


if __name__ == "__main__":
    print(f"wrote {main()}")
