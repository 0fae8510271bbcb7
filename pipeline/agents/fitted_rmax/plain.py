"""The model's named structures as the compiled calls from Python take them: plain tuples.

Numba types a plain tuple argument in compiled code and a NamedTuple in
Python, several times more slowly (the arguments of one model update: 15.6
against 41.5 us). So the three calls a step makes from Python
(`rebuild.update_rows`, `acting.q_all`, the planner's worklist in
`jumps.py`) take each structure as `tuple(x)` and name it again first thing,
`X(*t)`; inside the kernels every structure is named. `Plain` holds those
tuples, kept by the model until one of their arrays is replaced.
"""

from __future__ import annotations

from typing import NamedTuple


class Plain(NamedTuple):
    """`FittedModel`'s structures as `tuple(x)`, by name."""

    lists: tuple
    """By action: its `averager.Lists`."""
    own: tuple
    """By action: its own instances, `rows.InstanceArrays`."""
    buckets: tuple
    """By action: their `buckets.BucketArrays`."""
    fetched: tuple
    """`rows.SourceRows`."""
    pool: tuple
    """The source instances they point into, `rows.InstanceArrays`."""
    grid: tuple
    """`grid.GridArrays`."""
    stats: tuple
    """`rows.RowStats` by action."""
    rows: tuple
    """`compact.CompactRows`."""
    inf: tuple
    """`influence.Influence`."""
    far: tuple
    """`farindex.FarIndex`."""
    dense: tuple
    """`rows.Stencil`: one step's rows, dense."""
    step: tuple
    """`rebuild.StepRows`."""
    update: tuple
    """`rebuild.UpdateParams`."""
    act: tuple
    """`acting.ActParams`."""
