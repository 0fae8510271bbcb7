"""The memory a Fitted R-MAX grid takes is known before it is allocated (`model_bytes`)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import tasks
from pipeline.agents import make_agent
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.agents.fitted_rmax.memory import grid_temporary_bytes, model_bytes


def allocated(*objects: object) -> int:
    """Bytes of the distinct numpy arrays the objects hold as attributes."""
    seen: dict[int, int] = {}
    for obj in objects:
        for value in vars(obj).values():
            if isinstance(value, np.ndarray):
                seen[id(value)] = value.nbytes
    return sum(seen.values())


@pytest.mark.parametrize(
    ("task", "cfg"),
    [
        ("mc3d", FittedRMaxConfig()),
        ("mc3d", FittedRMaxConfig(grid_points=4, points=(("x", 5), ("y", 5)))),
        ("mc2d-standard", FittedRMaxConfig(grid_points=7)),
        ("mc2d-standard", FittedRMaxConfig(grid_points=20, points=(("x", 30),), min_fraction=0.02)),
    ],
)
def test_the_estimate_bounds_the_arrays_allocated(task: str, cfg: FittedRMaxConfig) -> None:
    """Fresh, the model allocates its pools only where instances reach: far below the bound."""
    spec = tasks.get_spec(task)
    agent = FittedRMaxAgent(spec, cfg)
    real = allocated(agent, agent.model, agent.model.grid) - agent.model.grid.offsets.nbytes
    estimate = model_bytes(spec, cfg, with_source=False) - grid_temporary_bytes(spec, cfg)
    assert real <= estimate, (estimate, real)


def test_the_estimate_bounds_a_model_whose_source_reaches_every_grid_point() -> None:
    """A source answers at every (x, a): every pool is filled at construction, still within the bound."""
    from tests.agents.test_source import OPTIONS, SPEC, StubSource

    agent = make_agent("fitted-rmax", SPEC, 0, OPTIONS, StubSource(w=0.3))
    assert isinstance(agent, FittedRMaxAgent)
    model = agent.model
    pools = [a for name in ("lst_idx", "lst_dist") for a in getattr(model, name)]
    real = allocated(agent, model, model.grid, model.src_pool) + sum(a.nbytes for a in pools)
    real -= model.grid.offsets.nbytes
    cfg = agent.cfg
    estimate = model_bytes(SPEC, cfg, with_source=True) - grid_temporary_bytes(SPEC, cfg)
    assert 0 < real <= estimate, (estimate, real)


def test_a_huge_grid_is_estimated_without_overflow() -> None:
    spec = tasks.get_spec("mc3d")
    assert model_bytes(spec, FittedRMaxConfig(grid_points=10**9), False) > 2**64
