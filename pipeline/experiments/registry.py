"""Every experiment `timbrel experiment NAME` can run, by name."""

from __future__ import annotations

from pipeline.experiments.mapping_transfer import MAPPING, MAPPING_AUTO
from pipeline.experiments.paper import FIG3, FIG4A, FIG5A, FIG5B, GUARD, RELEVANCE, SMOKE, Experiment
from pipeline.experiments.sensitivity import SENSITIVITY

EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (FIG3, FIG4A, FIG5A, FIG5B, GUARD, RELEVANCE, SENSITIVITY, MAPPING, MAPPING_AUTO, SMOKE)
}
"""The experiments by name; `all` runs every one that is not hidden (the paper's figures)."""


def resolve(name: str) -> list[Experiment]:
    """The experiments `name` stands for (`all`: every paper figure), or a ValueError listing the names."""
    if name == "all":
        return [e for e in EXPERIMENTS.values() if not e.hidden]
    try:
        return [EXPERIMENTS[name]]
    except KeyError:
        raise ValueError(
            f"unknown experiment {name!r}; choose one of {', '.join([*EXPERIMENTS, 'all'])}"
        ) from None
