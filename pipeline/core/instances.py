"""Where a model-based learner can get instances besides its own experience.

Fitted R-MAX builds the model of `(x, a)` from its own instances first; when
their total weight falls short of the exploration threshold it asks an
`InstanceSource` (TIMBREL's mapping stage) for more. The source answers in the
*target* task's raw coordinates, already translated; the learner weighs them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Neighbours:
    """Up to `k` instances for each of `m` query states, in the order the learner should add them.

    That is the source's ranking: TIMBREL's index gives the nearest of each
    alternative of χ_S first, then the second of each, and so on (or all by
    distance, `IndexConfig(merge="nearest")`); `round_size` says how many
    the learner adds at a time.

    Arrays are padded: `valid[i, j]` is False where query i has fewer than
    `j + 1` instances.
    """

    states: np.ndarray
    """(m, k, d) float64: instance states, in the target task's raw coordinates."""
    next_states: np.ndarray
    """(m, k, d) float64: their successors, same coordinates."""
    rewards: np.ndarray
    """(m, k) float64."""
    terminated: np.ndarray
    """(m, k) bool: the instance ended its episode at a goal."""
    valid: np.ndarray
    """(m, k) bool."""
    round_size: int = 1
    """The learner adds these instances a round at a time: `round_size` of them (the last round may be
    shorter), checking its threshold after each round. 1: one by one; TIMBREL's `whole-pairs` merge:
    one instance per alternative of χ_S, the paper's pair."""

    def __post_init__(self) -> None:
        if self.round_size < 1:
            raise ValueError(f"Neighbours.round_size must be at least 1, got {self.round_size}")


class InstanceSource(Protocol):
    """Translated instances near target states, for one target action at a time."""

    def neighbours(self, xs: np.ndarray, action: int, k: int) -> Neighbours:
        """Up to `k` instances of target action `action` near each row of `xs` (m, d)."""
        ...
