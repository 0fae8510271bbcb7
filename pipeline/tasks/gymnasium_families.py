"""Built-in families on Gymnasium's classic-control environments, beside the paper's Mountain Car tasks.

| task             | environment                  | what differs                                            |
|------------------|------------------------------|---------------------------------------------------------|
| `gym-mountaincar`| MountainCar-v0               | Gymnasium's own: force 0.001, 200 steps, a new start    |
|                  |                              | every episode (the paper's tasks keep one per trial)    |
| `cartpole`       | CartPole-v1                  | as it is: +1 per step, success = lasting 500 steps      |
| `cartpole-long`  | CartPole-v1                  | the pole twice as long (`length` 1.0, half the pole)    |
| `acrobot`        | Acrobot-v1                   | as it is: 6 components (cos, sin of both angles, both   |
|                  |                              | angular velocities), -1 per step, success = the goal    |
| `acrobot-light`  | Acrobot-v1                   | link masses 0.9 and 0.6, lengths 1.1 and 0.7 (the       |
|                  |                              | source of Tirinzoni et al., ICML 2018)                  |
| `acrobot-angles` | timbrel/AcrobotAngles-v1     | Acrobot-v1 observed as its 2 angles (period 2 pi) and   |
|                  |                              | 2 angular velocities (`AcrobotAnglesEnv`)               |

Every range is the environment's own observation bound (read from its space, so a float32 bound is
that float32 number) except where Gymnasium's bound is infinite: CartPole's cart velocity and pole
angular velocity get [-5, 5] (m/s and rad/s). Over 200 episodes each of a random policy, always-left,
always-right and a balancing controller, on both pole lengths, |x_dot| stayed below 3.9 and
|theta_dot| below 3.4; `tasks.make` clips a value beyond a range to it (with a warning).

A family's environment derives quantities from its parameters once, in its constructor; setting a
parameter afterwards (a task's `attributes`) leaves them stale. `FAMILIES[name].derive` recomputes
them after the attributes are set (`tasks.make`), unless the attributes set them too:

- CartPole: `total_mass = masspole + masscart`, `polemass_length = masspole * length`.
- Acrobot: the centres of mass `LINK_COM_POS_1/2` at half of `LINK_LENGTH_1/2` (Gymnasium's 0.5 for
  its lengths of 1; `LINK_LENGTH_2` itself enters the dynamics only through `LINK_COM_POS_2`). The
  moment of inertia `LINK_MOI` stays Gymnasium's 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

from pipeline.tasks.spec import Action, TaskSpec, Variable


@dataclass(frozen=True)
class Family:
    """A built-in family: the Gymnasium environments it is made of and what they derive."""

    name: str
    gym_ids: tuple[str, ...]
    """The Gymnasium ids of its environments: a task file on one of them belongs to the family."""
    derive: Callable[[Any, Mapping[str, Any]], None] | None = None
    """Recompute on `env.unwrapped` what its constructor derived, given the attributes just set."""


def _cartpole_derive(env: Any, given: Mapping[str, Any]) -> None:
    if "total_mass" not in given:
        env.total_mass = env.masspole + env.masscart
    if "polemass_length" not in given:
        env.polemass_length = env.masspole * env.length


def _acrobot_derive(env: Any, given: Mapping[str, Any]) -> None:
    for i in (1, 2):
        if f"LINK_COM_POS_{i}" not in given:
            setattr(env, f"LINK_COM_POS_{i}", getattr(env, f"LINK_LENGTH_{i}") / 2)


ANGLES_ID = "timbrel/AcrobotAngles-v1"

FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family("mountain-car", ()),  # the paper's: its own environment per task (`tasks.mountain_car`)
        Family("gym-mountaincar", ("MountainCar-v0",)),
        Family("cartpole", ("CartPole-v1",), _cartpole_derive),
        Family("acrobot", ("Acrobot-v1", ANGLES_ID), _acrobot_derive),
    )
}
"""Every built-in family by name."""


def family_of(gym_id: str) -> str:
    """The built-in family whose environment `gym_id` is, '' for an environment of the user's own."""
    return next((f.name for f in FAMILIES.values() if gym_id in f.gym_ids), "")


class AcrobotAnglesEnv(AcrobotEnv):
    """Acrobot-v1 observed as `[theta1, theta2, theta1_dot, theta2_dot]` (float64) instead of
    `[cos theta1, sin theta1, cos theta2, sin theta2, theta1_dot, theta2_dot]`.

    The dynamics, the reward, the start and the end are Acrobot-v1's; only the observation differs:
    the angles as Acrobot keeps them (wrapped into [-pi, pi], so each has period 2 pi: a learner that
    wraps sees -pi and pi as one state) and the velocities (bounded by +-4 pi and +-9 pi).
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(render_mode=render_mode)
        high = np.array([math.pi, math.pi, self.MAX_VEL_1, self.MAX_VEL_2], dtype=np.float64)
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)

    def _get_ob(self) -> np.ndarray:
        assert self.state is not None, "Call reset before using AcrobotAnglesEnv object."
        return np.array(self.state, dtype=np.float64)


def _f32(x: float) -> float:
    """`x` as a float32 observation bound gives it (Gymnasium's spaces are float32)."""
    return float(np.float32(x))


def _line(name: str, bound: float, unit: str) -> Variable:
    return Variable(name, -bound, bound, unit)


_CARTPOLE_VARIABLES = (
    _line("x", _f32(2.4 * 2), "m"),  # CartPole-v1's bound: twice x_threshold
    _line("x_dot", 5.0, "m/s"),  # unbounded in Gymnasium
    _line("theta", _f32(12 * 2 * math.pi / 360 * 2), "rad"),  # twice theta_threshold_radians
    _line("theta_dot", 5.0, "rad/s"),  # unbounded in Gymnasium
)
_ACROBOT_VARIABLES = (
    *(_line(n, 1.0, "") for n in ("cos_theta1", "sin_theta1", "cos_theta2", "sin_theta2")),
    _line("theta1_dot", _f32(AcrobotEnv.MAX_VEL_1), "rad/s"),
    _line("theta2_dot", _f32(AcrobotEnv.MAX_VEL_2), "rad/s"),
)
_ACROBOT_ACTIONS = (Action("negative"), Action("zero"), Action("positive"))
"""Torque -1, 0, +1 on the joint between the links."""


def _cartpole(task_id: str, attributes: tuple[tuple[str, Any], ...], description: str) -> TaskSpec:
    return TaskSpec(
        id=task_id,
        gym_id="CartPole-v1",
        variables=_CARTPOLE_VARIABLES,
        actions=(Action("left"), Action("right")),
        max_episode_steps=500,
        reward_range=(1.0, 1.0),
        discount=0.99,
        success="truncated",
        attributes=attributes,
        family="cartpole",
        description=description,
    )


def _acrobot(task_id: str, attributes: tuple[tuple[str, Any], ...], description: str) -> TaskSpec:
    return TaskSpec(
        id=task_id,
        gym_id="Acrobot-v1",
        variables=_ACROBOT_VARIABLES,
        actions=_ACROBOT_ACTIONS,
        max_episode_steps=500,
        reward_range=(-1.0, 0.0),
        attributes=attributes,
        family="acrobot",
        description=description,
    )


SPECS: dict[str, TaskSpec] = {
    spec.id: spec
    for spec in (
        TaskSpec(
            id="gym-mountaincar",
            gym_id="MountainCar-v0",
            variables=(Variable("x", -1.2, 0.6, "position"), Variable("x_dot", -0.07, 0.07, "position/step")),
            actions=(Action("left"), Action("neutral"), Action("right")),
            max_episode_steps=200,
            reward_range=(-1.0, -1.0),
            goal=(("x", 0.5), ("x_dot", 0.0)),
            family="gym-mountaincar",
            description="Gymnasium's MountainCar-v0: force 0.001, 200 steps, a new start every episode",
        ),
        _cartpole("cartpole", (), "Gymnasium's CartPole-v1: +1 per step, success is lasting 500 steps"),
        _cartpole("cartpole-long", (("length", 1.0),), "CartPole-v1 with a pole twice as long"),
        _acrobot("acrobot", (), "Gymnasium's Acrobot-v1: swing the tip above the bar"),
        _acrobot(
            "acrobot-light",
            (("LINK_MASS_1", 0.9), ("LINK_MASS_2", 0.6), ("LINK_LENGTH_1", 1.1), ("LINK_LENGTH_2", 0.7)),
            "Acrobot-v1 with lighter links: masses 0.9 and 0.6, lengths 1.1 and 0.7",
        ),
        TaskSpec(
            id="acrobot-angles",
            gym_id=ANGLES_ID,
            variables=(
                Variable("theta1", -math.pi, math.pi, "rad", period=2 * math.pi),
                Variable("theta2", -math.pi, math.pi, "rad", period=2 * math.pi),
                Variable("theta1_dot", -AcrobotEnv.MAX_VEL_1, AcrobotEnv.MAX_VEL_1, "rad/s"),
                Variable("theta2_dot", -AcrobotEnv.MAX_VEL_2, AcrobotEnv.MAX_VEL_2, "rad/s"),
            ),
            actions=_ACROBOT_ACTIONS,
            max_episode_steps=500,
            reward_range=(-1.0, 0.0),
            family="acrobot",
            description="Acrobot-v1 observed as its 2 angles (period 2 pi) and 2 angular velocities",
        ),
    )
}
"""The families' tasks by id."""


def register() -> None:
    """Register `AcrobotAnglesEnv` under `ANGLES_ID` (idempotent); the others are Gymnasium's own."""
    if ANGLES_ID not in gym.registry:
        gym.register(
            id=ANGLES_ID,
            entry_point="pipeline.tasks.gymnasium_families:AcrobotAnglesEnv",
            max_episode_steps=500,
        )
