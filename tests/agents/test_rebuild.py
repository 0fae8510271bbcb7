"""The one-call model update stops where a table is short and resumes: the same tables as with room.

The far lists are forced narrow (1 entry) so that instances at the left wall of
mc2d-standard, whose velocity jumps to 0, overflow them: rows of the grid
points near the wall get several successors beyond their stencil.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline import tasks
from pipeline.agents.fitted_rmax import model
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.agents.fitted_rmax.model import FittedModel
from pipeline.agents.fitted_rmax.rebuild import dense_scratch
from tests.agents.test_source import StubSource

SPEC = tasks.get_spec("mc2d-standard")
CFG = FittedRMaxConfig(grid_points=9, breadth=0.15, threshold=1.0)
WALL_HITS = [(-1.19, v) for v in (-0.05, -0.04, -0.03, -0.02)] * 2
"""Just right of the left wall, moving left: the next state is at the wall with velocity 0."""
TABLES = ("row_n", "pself", "qrew", "qknown", "known", "nsrc", "pterm", "rew", "cnt", "wsum")
"""Tables equal whatever the layout (where each row sits in the heap: compared by content, `_rows_in_use`)."""


def _table(m: FittedModel, name: str) -> np.ndarray:
    """One of TABLES: in the compact rows, the rows' figures, or the lists."""
    for part in (m.rows, m.row_stats):
        if name in part._fields:
            return getattr(part, name)
    return getattr(m, name)


def _narrow(m: FittedModel) -> FittedModel:
    """The model with far lists of one entry for the rows it rebuilds next."""
    m._far = 1
    m._dense = dense_scratch(m._dense.P.shape[0], m.grid.width, 1)
    m._plain = None
    return m


def _add_wall_hits(m: FittedModel, action: int = 0) -> list[np.ndarray]:
    changed = []
    for p, v in WALL_HITS:
        nxt_p, nxt_v = max(p + v, -1.2), 0.0  # the wall stops the car (physics.py)
        changed.append(m.add(np.array([p, v]), action, -1.0, np.array([nxt_p, nxt_v]), False))
    return changed


def _influence_by_state(m: FittedModel) -> np.ndarray:
    """P(y | x, a) by (y, stencil offset, a) as the predecessor lists hold it (an entry listed with
    all-zero probabilities shows as -1)."""
    out = np.zeros((m.grid.size, m.grid.width, m.task.n_actions))
    for y in np.flatnonzero(m.inf.slot >= 0):
        b = m.inf.slot[y]
        for k in range(b, b + m.inf.n[y]):
            p = m.inf.p[k]
            out[y, m.inf.o[k]] = p if p.any() else -1.0
    return out


def _rows_in_use(m: FittedModel) -> list[tuple[list[int], list[float], list[int]]]:
    """Every compact row's entries in use (successor, probability, offset), by (x, a)."""
    out = []
    for x in range(m.grid.size):
        for a in range(m.task.n_actions):
            r = m.rows
            s, n = r.row_start[x, a], r.row_n[x, a]
            out.append((list(r.row_idx[s : s + n]), list(r.row_p[s : s + n]), list(r.row_off[s : s + n])))
    return out


def _far_index(m: FittedModel) -> list[list[tuple[int, float]]]:
    r = m.far
    return [sorted(zip(r.code[r.slot[y], : r.n[y]], r.p[r.slot[y], : r.n[y]], strict=True)) if r.n[y] else []
            for y in range(m.grid.size)]  # fmt: skip


def _assert_same_tables(got: FittedModel, want: FittedModel) -> None:
    for name in TABLES:
        assert np.array_equal(_table(got, name), _table(want, name)), name
    assert _rows_in_use(got) == _rows_in_use(want)
    assert np.array_equal(_influence_by_state(got), _influence_by_state(want))
    assert _far_index(got) == _far_index(want)


def test_a_far_list_overflow_widens_the_lists_and_gives_the_tables_of_enough_room() -> None:
    narrow, roomy = _narrow(FittedModel(SPEC, CFG)), FittedModel(SPEC, CFG)
    changed_narrow, changed_roomy = _add_wall_hits(narrow), _add_wall_hits(roomy)
    assert narrow._far > 1  # it overflowed and grew
    far = [sum(o < 0 for o in off) for _, _, off in _rows_in_use(narrow)]
    assert max(far) > 1  # rows with several far entries
    for got, want in zip(changed_narrow, changed_roomy, strict=True):
        assert np.array_equal(got, want)
    _assert_same_tables(narrow, roomy)


def test_rows_that_become_unknown_in_an_overflowing_rebuild_are_cleared() -> None:
    """Switching the source off, rows filled by it become unknown; with the far lists overflowing in
    the same rebuild, they must still drop out of the predecessor lists (they once stayed listed)."""
    with_source = FittedModel(SPEC, CFG, StubSource(w=0.3))
    assert with_source.row_stats.known.all()  # every row filled from the source
    _add_wall_hits(with_source)
    _narrow(with_source).switch_off_source()
    assert with_source._far > 1
    own_only = FittedModel(SPEC, CFG)
    _add_wall_hits(own_only)
    assert own_only.row_stats.known[0].any() and not own_only.row_stats.known[0].all()
    _assert_same_tables(with_source, own_only)


def test_a_source_filling_every_row_at_once_gives_the_rows_of_a_model_with_room(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A source's first fill rebuilds every row, growing the pools as it goes: the rows must be those
    of a model allocated whole. (Such a call once resumed with fresh scratch after a pool grew and
    compacted zeroed rows: rows known from the source, with no successors.)"""
    cfg = dataclasses.replace(CFG, min_weight=0.01)  # an instance reaches a few points: pools pay
    whole = FittedModel(SPEC, cfg, StubSource(w=0.3))
    monkeypatch.setattr(model, "DENSE_BYTES", 0)
    grown = FittedModel(SPEC, cfg, StubSource(w=0.3))
    assert grown._reach < grown.grid.size
    assert grown.row_stats.known.all()
    mass = np.array([sum(p) for _, p, _ in _rows_in_use(grown)]).reshape(grown.rows.row_n.shape)
    assert np.allclose(mass + grown.rows.pself + grown.row_stats.pterm.T, 1.0)  # every row a distribution
    for name in TABLES:
        assert np.array_equal(_table(grown, name), _table(whole, name)), name
    assert _rows_in_use(grown) == _rows_in_use(whole)
    assert np.array_equal(_influence_by_state(grown), _influence_by_state(whole))
    assert _far_index(grown) == _far_index(whole)
