"""`value_grid._used_sources`: the distinct (action, state) source instances, as `np.unique(axis=0)`."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from pipeline.agents.fitted_rmax.value_grid import _used_sources


def test_used_sources_are_the_sorted_distinct_rows_of_the_used_slots() -> None:
    rng = np.random.default_rng(0)
    n_actions, size, slots, d = 3, 40, 6, 2
    pool = np.round(rng.uniform(-1, 1, (25, d)), 1)  # rounded: many equal states, as neighbours share them
    pool[7] = pool[3]  # two pool entries with the same state count once per action
    idx = rng.integers(0, len(pool), (n_actions, size, slots)).astype(np.int32)
    used = rng.integers(0, slots + 1, (n_actions, size))
    task = SimpleNamespace(n_dims=d, unscale=lambda s: 10.0 * s)
    model = SimpleNamespace(
        task=task, source=object(), fetched=SimpleNamespace(idx=idx), src_pool=SimpleNamespace(state=pool)
    )

    states, actions = _used_sources(model, used)  # type: ignore[arg-type]

    mask = np.arange(slots)[None, None, :] < used[:, :, None]
    a = np.broadcast_to(np.arange(n_actions)[:, None, None], mask.shape)[mask]
    rows = np.unique(np.column_stack([a, pool[idx[mask]]]), axis=0)
    np.testing.assert_array_equal(actions, rows[:, 0].astype(np.int64))
    np.testing.assert_array_equal(states, 10.0 * rows[:, 1:])
