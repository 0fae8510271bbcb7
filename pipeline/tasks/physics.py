"""Generalized Mountain Car dynamics, shared by the 2D and 3D tasks.

The public RL-Library / Sutton code, one update per spatial dimension d:

    v_d += force * push_d - gravity * cos(3 p_d);  v_d = clip(v_d, -0.07, 0.07)
    p_d += v_d;                                    p_d = clip(p_d, -1.2, 0.6)

then a wall stops the velocity of a dimension that hits it: the left wall only
in 2D, both walls in 3D (RL-Library's 3D code).

Erratum: the paper prints the gravity term as `-0.025 cos(3x)`. Every public
implementation uses 0.0025; with 0.025 the goal is unreachable under the 0.07
velocity bound. We use 0.0025.
"""

from __future__ import annotations

import numpy as np

POSITION_MIN = -1.2
POSITION_MAX = 0.6
SPEED_MAX = 0.07
GRAVITY = 0.0025


def step_dynamics(
    position: np.ndarray,
    velocity: np.ndarray,
    push: np.ndarray,
    force: float,
    gravity: float = GRAVITY,
    right_wall: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of every spatial dimension; returns new (position, velocity) arrays.

    Works elementwise, so the arrays may hold one dimension each of one car or
    many cars at once.
    """
    # np.minimum(np.maximum(...)) is np.clip without its Python overhead, which dominates a one-car step.
    velocity = velocity + force * push - gravity * np.cos(3.0 * position)
    velocity = np.minimum(np.maximum(velocity, -SPEED_MAX), SPEED_MAX)
    position = np.minimum(np.maximum(position + velocity, POSITION_MIN), POSITION_MAX)
    stopped = (position == POSITION_MIN) & (velocity < 0)
    if right_wall:
        stopped |= (position == POSITION_MAX) & (velocity > 0)
    velocity[stopped] = 0.0  # this call's own array
    return position, velocity


def step_one(
    position: float, velocity: float, push: float, force: float, gravity: float, right_wall: bool
) -> tuple[float, float]:
    """`step_dynamics` for one spatial dimension of one car, in Python floats: the same operations in
    the same order (NumPy's own `cos`), without NumPy's per-call overhead on one-element arrays."""
    velocity = velocity + force * push - gravity * float(np.cos(3.0 * position))
    velocity = min(max(velocity, -SPEED_MAX), SPEED_MAX)
    position = min(max(position + velocity, POSITION_MIN), POSITION_MAX)
    at_wall = (position == POSITION_MIN and velocity < 0) or (
        right_wall and position == POSITION_MAX and velocity > 0
    )
    return position, 0.0 if at_wall else velocity


def height(position: np.ndarray) -> np.ndarray:
    """Height of the mountain above a position: `sin(3 p)` (summed over dimensions in 3D)."""
    return np.sin(3.0 * np.asarray(position))
