"""`FittedRMaxConfig` and its presets: the paper's `mc3d` values, a tuned 2D preset, the C++ defaults.

Presets live in a registry dict (`PRESETS`) keyed by name; `resolve_config`
turns a task and the factory's options (config field names plus `preset`)
into a validated config. How the 2D preset was chosen is in its docstring
below and in docs/reproduction.md.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pipeline.agents.base import typed_options
from pipeline.agents.fitted_rmax.guard import GUARDS
from pipeline.tasks.spec import TaskSpec

MAY_BE_INFINITE = frozenset({"jump_sweeps"})
"""Config fields where infinity means something (never jump); every other number must be finite."""


@dataclass(frozen=True)
class FittedRMaxConfig:
    """Parameters of Fitted R-MAX; defaults are the paper's `mc3d` values (Section 4.3)."""

    grid_points: int = 9
    """Grid values per state variable, uniform over its scaled range [0, 1], where `points` names none
    (paper: 9 per velocity)."""
    points: tuple[tuple[str, int], ...] = ()
    """Grid values of named variables (`--set points.x=8`), overriding `grid_points` (paper: 8 per
    position, `x` and `y`)."""
    breadth: float = 0.4
    """Model breadth b of the Gaussian weight exp(-(d/b)^2), d Euclidean in scaled units (paper: 0.4)."""
    min_fraction: float = 0.1
    """Stop at the first instance (nearest first) adding less than this fraction of the cumulative weight."""
    min_weight: float = 0.0
    """Ignore instances whose weight is below this (the original C++ code's `minWeight`; paper: none)."""
    threshold: float = 1.0
    """Exploration threshold: total weight below this makes (x, a) unknown, i.e. optimistic (paper: 1.0)."""
    discount: float | None = None
    """The discount gamma of planning (`--set discount=0.99`); None: the task's (`TaskSpec.discount`)."""
    v_max: float = 0.0
    """Value of the optimistic state s_opt in undiscounted planning (gamma = 1): 0 because every reward
    is at most 0. Where gamma < 1 it is derived from the task: max(R_max, 0) / (1 - gamma)
    (`planning_bounds`)."""
    residual: float = 0.01
    """Plan after every step until the Bellman residual is at most this."""
    value_floor: float = -1.0e4
    """Lower bound on V in undiscounted planning: keeps it finite where the model has closed loops. Where
    gamma < 1 it is derived from the task: min(R_min, 0) / (1 - gamma) (`planning_bounds`)."""
    max_source_instances: int = 20
    """At most this many source (TIMBREL) instances per (x, a) (paper, Section 5: 20)."""
    max_backups: int = 50_000_000
    """Safety cap on state-action backups per planning call (a run that hits it says so in its stats)."""
    jump_sweeps: float = 50.0
    """A planning call that has not converged after this many sweeps' worth of backups jumps to the
    greedy policy's exact value (a sparse solve) and goes on: same fixed point, reached sooner."""
    plan_every: int = 1
    """Plan after every `plan_every` steps (1: Algorithm 1, after every step)."""
    transfer_guard: str = "on"
    """With a source: the negative-transfer guard (`guard.GUARDS`): `on` (switch the source off once the
    value where the agent acts is at the value floor), `none` (the paper's TIMBREL)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value) and f.name not in MAY_BE_INFINITE:
                raise ValueError(f"bad Fitted R-MAX config: {f.name} must be a finite number, got {value}")
        checks: list[tuple[bool, str]] = [
            (self.grid_points >= 2, "grid_points must be >= 2 (an empty or 1-point grid)"),
            *(
                (
                    type(k) is int and k >= 2,
                    f"points.{name} must be a whole number >= 2 (an empty or 1-point grid)",
                )
                for name, k in self.points
            ),
            (self.breadth > 0 and math.isfinite(self.breadth), "breadth b must be a positive number"),
            (  # the model divides by b^2: it must be a finite, non-zero float too
                0 < self.breadth * self.breadth < math.inf,
                f"breadth b = {self.breadth:g}: its square b^2 is not a finite, non-zero number "
                "(keep b between about 1e-150 and 1e150)",
            ),
            (0 < self.min_fraction < 1, "min_fraction must lie in (0, 1)"),
            (0 <= self.min_weight < 1, "min_weight must lie in [0, 1)"),
            (  # the reach of an instance is sqrt(b^2 log(1 / min_weight)): 1 / min_weight must be finite
                self.min_weight == 0 or 1.0 / self.min_weight < math.inf,
                f"min_weight = {self.min_weight:g} is too small a number (its reciprocal overflows); "
                "use 0 for no minimum weight",
            ),
            (self.threshold > 0, "threshold must be positive"),
            (
                self.discount is None or (math.isfinite(self.discount) and 0 < self.discount <= 1),
                f"discount must lie in (0, 1] (or be left out for the task's), got {self.discount}",
            ),
            (self.residual > 0, "residual must be positive"),
            (self.value_floor < self.v_max, "value_floor must be below v_max"),
            (self.max_source_instances >= 0, "max_source_instances must be >= 0"),
            (self.max_backups > 0, "max_backups must be positive"),
            (self.jump_sweeps > 0, "jump_sweeps must be positive (inf: never jump)"),
            (self.plan_every >= 1, "plan_every must be >= 1"),
            (self.transfer_guard in GUARDS, f"transfer_guard must be one of {', '.join(GUARDS)}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"bad Fitted R-MAX config: {message}")

    @property
    def max_included(self) -> int:
        """Capacity of a nearest-first list: instance j > 1 passes only if j - 1 <= 1 / min_fraction."""
        return math.floor(1.0 / self.min_fraction) + 2

    def grid(self, task: TaskSpec) -> tuple[int, ...]:
        """Grid values per state variable of `task`, in its variable order."""
        named = dict(self.points)
        return tuple(named.get(v.name, self.grid_points) for v in task.variables)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class PlanningBounds:
    """What planning on a task's fitted model uses: the discount and the two bounds of the values."""

    gamma: float
    """The discount: the config's `discount`, else the task's."""
    v_max: float
    """The value of an unknown (x, a), an upper bound on every value."""
    floor: float
    """The value floor, a lower bound on every value."""


def planning_bounds(task: TaskSpec, cfg: FittedRMaxConfig) -> PlanningBounds:
    """gamma, V_max and the floor of planning on `task` (docs/design.md, "Discount, V_max and wrapping").

    gamma = 1 (the paper's tasks): the config's `v_max` and `value_floor`, unchanged; a task that can pay
    a positive reward is refused, for its values would grow without bound. gamma < 1: every return lies
    between min(R_min, 0) / (1 - gamma) and max(R_max, 0) / (1 - gamma) (terminal states are worth 0),
    so those are V_max and the floor, from the task's reward range.
    """
    gamma = task.discount if cfg.discount is None else cfg.discount
    r_min, r_max = task.reward_range
    if gamma >= 1.0:
        if r_max > 0:
            raise ValueError(
                f"task {task.id} pays rewards up to {r_max:g} and planning is undiscounted (gamma = 1): "
                "its values would grow without bound and planning would not converge; set a discount < 1 "
                "(--set discount=0.99, or the task's discount)"
            )
        return PlanningBounds(1.0, cfg.v_max, cfg.value_floor)
    v_max = max(r_max, 0.0) / (1.0 - gamma)
    floor = min(r_min, 0.0) / (1.0 - gamma)
    if floor >= v_max:  # every reward is 0: any band below V_max does (the values are all 0)
        floor = v_max - 1.0
    return PlanningBounds(gamma, v_max, floor)


@dataclass(frozen=True)
class Preset:
    """A named set of config values, with the tasks it was chosen for."""

    values: Mapping[str, Any]
    """Config fields it sets (the rest keep the paper's defaults)."""
    doc: str
    """Why these values."""
    tasks: tuple[str, ...] = field(default=())
    """Tasks it was tuned on (empty: any task)."""
    rule: Callable[[TaskSpec], Mapping[str, Any]] | None = None
    """Values that depend on the task (`values` win over them): the `default` preset's."""

    def values_for(self, task: TaskSpec) -> dict[str, Any]:
        """The config fields it sets for `task`."""
        return {**(self.rule(task) if self.rule is not None else {}), **self.values}


PRESETS: dict[str, Preset] = {
    "paper": Preset(
        {"points": (("x", 8), ("y", 8))},
        "The paper's mc3d values (Section 4.3): grid 8 per position (x, y), 9 per velocity, b = 0.4, "
        "minFraction 0.1, threshold 1.0, V_max = 0.",
        ("mc3d",),
    ),
    "mc2d": Preset(
        {"grid_points": 7, "breadth": 0.25, "threshold": 8.0},
        "Chosen for mc2d-standard (the paper does not print its 2D values): a 7x7 grid, b = 0.25, "
        "threshold 8. Of about 25 settings tried (12 seeds x 100 episodes for the finalists; "
        "docs/reproduction.md), the one within 25% of all four of the paper's figures (422, 298, 238 steps "
        "per episode over episodes 1-5, 1-10, 1-20; 24,480 transitions in 100 episodes) with every "
        "trial reaching the goal.",
        ("mc2d-standard", "mc2d-nogoal", "mc2d-highpower"),
    ),
    "original": Preset(
        {
            "grid_points": 17,
            "breadth": 1.0 / 16.0,
            "min_weight": 0.01,
            "min_fraction": 0.01,
        },
        "The original C++ code's defaults: b = 1/16, grid spacing 1/16 of each range anchored at 0 "
        "(17 points per variable), minWeight 0.01, minFraction 0.01.",
    ),
}
DEFAULT_GRID_BUDGET = 5000
"""About how many grid points the `default` preset's grid has at most (mc3d's paper grid: 5,184)."""
DEFAULT_POINTS = (5, 17)
"""The fewest and the most grid values per variable of the `default` preset."""
DEFAULT_BREADTH_CELLS = 2.0
"""The `default` preset's breadth b in grid spacings (the paper's mc3d: 3.2 of its 1/8 spacing; the mc2d
preset: 1.5 of 1/6; the original C++ defaults: 1 of 1/16)."""


def default_settings(task: TaskSpec) -> dict[str, Any]:
    """The `default` preset's rule for a task of k variables (docs/design.md, "Settings for a new task").

    Grid values per variable: round(5000^(1/k)) within [5, 17], the same for every variable (17 for
    k <= 3, 8 for k = 4, 5 for k = 5 or 6: the grid stays near the mc3d paper grid's 5,184 points
    until the floor of 5 values takes over). A variable that wraps gets one value fewer than the
    others (its circle has as many cells as values, a line one cell fewer), so that both have the same
    spacing. Breadth b: 2 grid spacings, b = 2 / (points - 1) in scaled units, so that a grid point's
    model draws on the instances within about a cell or two of it, whatever the grid. The rest keeps
    the paper's values (threshold 1.0, minFraction 0.1).
    """
    k = task.n_dims
    low, high = DEFAULT_POINTS
    points = min(max(round(DEFAULT_GRID_BUDGET ** (1.0 / k)), low), high)
    values: dict[str, Any] = {"grid_points": points, "breadth": DEFAULT_BREADTH_CELLS / (points - 1)}
    wraps = tuple((v.name, points - 1) for v in task.variables if v.period is not None)
    if wraps:
        values["points"] = wraps
    return values


PRESETS["default"] = Preset(
    {},
    "For a task no preset was chosen for (`default_settings`): grid values per variable round(5000^(1/k)) "
    "within [5, 17] for k variables (a wrapping variable one fewer: the same spacing), breadth b = 2 grid "
    "spacings, the paper's minFraction 0.1 and threshold 1.0.",
    rule=default_settings,
)
"""Presets by name; a task's default is the first whose `tasks` names it (`paper` for mc3d, `mc2d` for the
2D tasks), else `default`."""


def default_preset(task: TaskSpec) -> str:
    """The preset a task runs with unless told otherwise."""
    return next((name for name, p in PRESETS.items() if task.id in p.tasks), "default")


DEFAULT_PRESET: Callable[[TaskSpec], str] = default_preset


def resolve_config(task: TaskSpec, options: Mapping[str, Any] | None = None) -> tuple[FittedRMaxConfig, str]:
    """Config for `task` from options (config field names and `preset`), and the preset name used."""
    opts = dict(options or {})
    preset_name = str(opts.pop("preset", None) or DEFAULT_PRESET(task))
    if preset_name not in PRESETS:
        raise ValueError(f"unknown Fitted R-MAX preset {preset_name!r}; choose one of {', '.join(PRESETS)}")
    named = {k: opts.pop(k) for k in [k for k in opts if k.startswith("points.")]}
    preset = PRESETS[preset_name].values_for(task)
    discount = _discount_option(opts.pop("discount", preset.get("discount")))
    for key in named:
        if key[len("points.") :] not in task.variable_names:
            raise ValueError(
                f"Fitted R-MAX option {key}: task {task.id} has no variable {key[len('points.') :]!r}; "
                f"it has {', '.join(task.variable_names)}"
            )
    names = {f.name for f in dataclasses.fields(FittedRMaxConfig)} - {"points"}
    unknown = sorted(set(opts) - names)
    if unknown:
        raise ValueError(
            f"unknown Fitted R-MAX option {', '.join(unknown)}; valid: preset, {', '.join(sorted(names))}"
        )
    values = {k: v for k, v in preset.items() if k not in ("points", "discount")}
    values = typed_options(FittedRMaxConfig(), {**values, **opts}, "Fitted R-MAX")
    points = dict(preset.get("points", ()))
    for key, value in named.items():
        try:
            points[key[len("points.") :]] = typed_options(FittedRMaxConfig(), {"grid_points": value}, "")[
                "grid_points"
            ]
        except ValueError:
            raise ValueError(f"bad Fitted R-MAX option {key}={value!r}: expected a whole number") from None
    return FittedRMaxConfig(**values, points=tuple(points.items()), discount=discount), preset_name


def wrapping(task: TaskSpec, cfg: FittedRMaxConfig) -> tuple[bool, ...]:
    """Which of `task`'s variables wrap on the grid (`Variable.period`), refusing what the grid cannot hold.

    A variable that wraps must span exactly one period (its scaled period is then 1: the grid is a
    circle of `points` values) and have at least 3 grid values (so that its stencil neighbours either
    side are distinct points).
    """
    out = []
    for v, n in zip(task.variables, cfg.grid(task), strict=True):
        if v.period is None:
            out.append(False)
            continue
        if not math.isclose(v.period, v.span, rel_tol=1e-9):
            raise ValueError(
                f"variable {v.name} of task {task.id} wraps with period {v.period:g} but its range "
                f"[{v.low:g}, {v.high:g}] spans {v.span:g}: Fitted R-MAX needs a wrapping variable's range "
                "to be one period (set low and high one period apart)"
            )
        if n < 3:
            raise ValueError(
                f"variable {v.name} of task {task.id} wraps: it needs at least 3 grid values, got {n} "
                f"(--set points.{v.name}=3 or more)"
            )
        out.append(True)
    return tuple(out)


def _discount_option(value: Any) -> float | None:
    """The `discount` option as a number, None (the task's) for none, '' or `task`."""
    if value is None or (isinstance(value, str) and value.strip().lower() in ("", "task", "none")):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"bad Fitted R-MAX option discount={value!r}: expected a number in (0, 1] or 'task'"
        ) from None
