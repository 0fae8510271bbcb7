"""What a Fitted R-MAX grid can take in memory, known before it is allocated (to refuse a grid too large)."""

from __future__ import annotations

import math

from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.tasks.spec import TaskSpec


def grid_temporary_bytes(task: TaskSpec, cfg: FittedRMaxConfig) -> int:
    """Bytes of the temporaries `StateGrid` needs for its neighbour table (freed once it is built)."""
    width = 3**task.n_dims
    return math.prod(cfg.grid(task)) * width * (8 * task.n_dims + 9)  # idx, inside, flat


def model_bytes(task: TaskSpec, cfg: FittedRMaxConfig, with_source: bool) -> int:
    """At most the bytes of the grid, the model's tables and the agent's values once instances reach every
    grid point: the dense layout that the model's pools (allocated where instances reach) stay within.

    In Python integers (a huge grid must not overflow before it is refused); `tests/agents/test_memory.py`
    checks it against the arrays really allocated, fresh and with a source that reaches everywhere.
    """
    n, na, d = math.prod(cfg.grid(task)), task.n_actions, task.n_dims
    width, k, far, rows = 3**d, cfg.max_included, 1 << d, 2 << d
    s = max(cfg.max_source_instances, 1) if with_source else 1
    per_pair = (
        12 * k + 8 * 3 + 8 * width + 16 * far  # lst_idx (int32)/dist, cnt, wsum, reach2, P, far_idx/p
        + 8 * 2 + 1 + 8  # pterm, rew, known, nsrc
        + 16 * rows + 8 + 8 + 8 * 2 + 8 * 2 + 1  # row heap entries, row_start, row_n, pself, qrew, qknown
        + 8 + s * (4 + 16 * d + 9)  # src_cnt, src_idx, and at worst a pool entry per slot
    )  # fmt: skip
    per_point = (
        16 * d + 8 * width  # the grid's index, states and neighbours
        + 16  # row_ext, row_cap
        + 8 + 32 + 32 + 8 + width * (8 * na + 10) + 8 + 16 + 8 + 1  # rev.*, inf_*, dirty, _changed, _replan
        + 8 + 8 * na  # the agent's V and C
    )  # fmt: skip
    return n * (na * per_pair + per_point) + grid_temporary_bytes(task, cfg)
