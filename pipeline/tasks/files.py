"""Task files (TOML) and Gymnasium environments as `TaskSpec`s: `load` and `from_gymnasium`.

    id = "my-cartpole-long"               # letters, digits and '-'
    env = "CartPole-v1"                   # anything gymnasium.make takes, including "module:Id"
    description = "CartPole with a pole twice as long"
    max_episode_steps = 500               # optional; default: the registration's
    discount = 0.99                       # optional
    success = "truncated"                 # optional: "terminated" (default) or "truncated"
    actions = ["left", "right"]           # optional: names, in index order
    [make]                                # optional: keyword arguments of gymnasium.make
    [attributes]                          # optional: set on env.unwrapped after make, as given
    length = 1.0
    [reward]                              # the range of one step's reward
    low = 1.0
    high = 1.0
    [[variables]]                         # optional: one per observation component, in order
    name = "x"                            # low and high: optional where the space bounds them
    low = -2.4
    high = 2.4

What a file leaves out comes from the built-in task of its environment where there is one and
the file has no [make] (a file on CartPole-v1 gets `cartpole`'s variables, actions, reward,
discount and success), else from the environment: variables `x0, x1, ...` with the observation
space's bounds, actions `a0, a1, ...`, the registration's step limit, the environment's
`reward_range` if it has one, discount 1 and success `terminated`. A bound Gymnasium leaves
infinite needs a range in the file.

Every problem is one `ValueError` line naming the file and the key. A spec from a file is plain
data: datasets store it (`TaskSpec.to_dict`), so they read where the file is not.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pipeline.core import files
from pipeline.tasks import gymnasium_families, mountain_car
from pipeline.tasks.spec import SUCCESS_RULES, Action, TaskSpec, Variable, check_spec

KEYS = (
    "id", "env", "description", "max_episode_steps", "discount", "success", "actions", "make",
    "attributes", "reward", "variables",
)  # fmt: skip
"""The keys of a task file."""
VARIABLE_KEYS = ("name", "low", "high", "unit", "period")
ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9-]*")
BUILTIN: dict[str, TaskSpec] = {**mountain_car.SPECS, **gymnasium_families.SPECS}
"""Every built-in task by id (`tasks.SPECS`; here so that this module needs no `pipeline.tasks`)."""


class _Where:
    """Where a problem is, for its message: `task file PATH: KEY: ...` or `from_gymnasium(ENV): ...`."""

    def __init__(self, origin: str) -> None:
        self.origin = origin

    def error(self, key: str, message: str) -> ValueError:
        return ValueError(f"{self.origin}: {key}: {message}" if key else f"{self.origin}: {message}")


def is_task_file(task: object) -> bool:
    """Whether a `--task` value names a task file (a path ending in .toml) rather than a built-in id."""
    return isinstance(task, str | os.PathLike) and os.fspath(task).lower().endswith(".toml")


def load(path: str | os.PathLike[str]) -> TaskSpec:
    """The `TaskSpec` a task file describes; every problem a `ValueError` naming the file and the key."""
    path = Path(path)
    where = _Where(f"task file {path}")
    found = files.kind(path)
    if found != "a file":
        raise where.error("", f"{found}, not a TOML task file; pass a task file with --task FILE.toml")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise where.error("", f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    deep = files.nesting_problem(text)
    if deep:
        raise where.error("", f"{deep}; a task file is a few flat tables")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise where.error("", f"not valid TOML: {exc}") from None
    unknown = [k for k in data if k not in KEYS]
    if unknown:
        raise where.error(unknown[0], f"unknown key; a task file has {', '.join(KEYS)}")
    for key in ("id", "env"):
        if key not in data:
            raise where.error(key, f'missing: add {key} = "..." (see docs/tasks.md)')
    reward = data.get("reward")
    if reward is not None:
        reward = _table(reward, "reward", where)
        extra = [k for k in reward if k not in ("low", "high")]
        if extra or set(reward) != {"low", "high"}:
            raise where.error("reward", "must be a table of low and high, the range of one step's reward")
        reward = (_number(reward["low"], "reward.low", where), _number(reward["high"], "reward.high", where))
    return _build(
        where,
        task_id=_text(data["id"], "id", where),
        env_id=_text(data["env"], "env", where),
        description=_text(data.get("description", ""), "description", where),
        max_episode_steps=data.get("max_episode_steps"),
        discount=data.get("discount"),
        success=data.get("success"),
        actions=data.get("actions"),
        make_kwargs=_scalars(data.get("make", {}), "make", where),
        attributes=_scalars(data.get("attributes", {}), "attributes", where),
        reward=reward,
        variables=data.get("variables"),
    )


def from_gymnasium(env_id: str, **overrides: Any) -> TaskSpec:
    """The `TaskSpec` of a Gymnasium environment (a Box of states, discrete actions), from its spaces.

    `overrides` are a task file's keys: `id` (default: the environment id, lower case, other
    characters as '-'), `description`, `max_episode_steps`, `discount`, `success`, `actions` (names),
    `make` and `attributes` (dicts), `reward` ((low, high)) and `variables` (`Variable`s, names, or
    dicts of a task file's variable keys). A `ValueError` says what is missing, e.g. the range of a
    variable Gymnasium leaves unbounded.
    """
    where = _Where(f"from_gymnasium({env_id!r})")
    unknown = [k for k in overrides if k not in KEYS or k == "env"]
    if unknown:
        raise where.error(unknown[0], f"unknown key; choose among {', '.join(k for k in KEYS if k != 'env')}")
    variables = overrides.get("variables")
    if variables is not None:
        variables = [_variable_table(v) for v in variables]
    reward = overrides.get("reward")
    if reward is not None:
        low, high = reward
        reward = (_number(low, "reward low", where), _number(high, "reward high", where))
    default_id = re.sub(r"[^A-Za-z0-9]+", "-", env_id).strip("-").lower()
    return _build(
        where,
        task_id=_text(overrides.get("id", default_id), "id", where),
        env_id=env_id,
        description=_text(overrides.get("description", ""), "description", where),
        max_episode_steps=overrides.get("max_episode_steps"),
        discount=overrides.get("discount"),
        success=overrides.get("success"),
        actions=overrides.get("actions"),
        make_kwargs=_scalars(dict(overrides.get("make", {})), "make", where),
        attributes=_scalars(dict(overrides.get("attributes", {})), "attributes", where),
        reward=reward,
        variables=variables,
    )


def _variable_table(v: Any) -> Any:
    if isinstance(v, Variable):
        return {"name": v.name, "low": v.low, "high": v.high, "unit": v.unit, "period": v.period}
    return {"name": v} if isinstance(v, str) else v


# --- one key at a time -------------------------------------------------------
def _text(value: Any, key: str, where: _Where) -> str:
    if not isinstance(value, str):
        raise where.error(key, f"is {value!r}, not a string in quotes")
    return value


def _number(value: Any, key: str, where: _Where) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise where.error(key, f"is {value!r}, not a finite number")
    return float(value)


def _table(value: Any, key: str, where: _Where) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise where.error(key, f"is {value!r:.60}, not a table ([{key}])")
    return value


def _scalars(value: Any, key: str, where: _Where) -> dict[str, Any]:
    """A table of names = strings, numbers or booleans (so that the spec is JSON, as datasets store it)."""
    for name, item in _table(value, key, where).items():
        if not isinstance(item, str | int | float | bool) or (
            isinstance(item, float) and not math.isfinite(item)
        ):
            raise where.error(f"{key}.{name}", f"is {item!r:.60}: a string, a finite number or true/false")
    return dict(value)


def _whole(value: Any, key: str, where: _Where) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise where.error(key, f"is {value!r}, not a whole number >= 1")
    return int(value)


# --- the spec ------------------------------------------------------------------
def _spaces(
    env_id: str, make_kwargs: dict[str, Any], where: _Where
) -> tuple[spaces.Box, int, int | None, Any]:
    """The environment's observation Box, its number of actions, its registered step limit and its
    `reward_range` (an attribute older environments have; None where it has none)."""
    try:
        env = gym.make(env_id, **make_kwargs)
    except (gym.error.Error, ImportError, TypeError, ValueError) as exc:
        line = str(exc).replace("\n", " ")
        raise where.error(
            "env", f"gymnasium.make({env_id!r}) failed ({type(exc).__name__}: {line}); name a registered "
            "id, or module:Id with the module on the Python path"
        ) from None  # fmt: skip
    try:
        obs, act = env.observation_space, env.action_space
        reward_range = getattr(env.unwrapped, "reward_range", None)
        limit = env.spec.max_episode_steps if env.spec is not None else None
    finally:
        env.close()
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1:
        raise where.error("env", f"{env_id}'s observation space is {obs}: timbrel needs a 1-D Box of states")
    if not isinstance(act, spaces.Discrete) or int(act.start) != 0:
        raise where.error("env", f"{env_id}'s action space is {act}: timbrel needs Discrete(n) actions")
    return obs, int(act.n), limit, reward_range


def as_registered(env_id: str) -> TaskSpec | None:
    """The built-in task that is `env_id` as registered (no make arguments, no attributes), if any."""
    return next(
        (s for s in BUILTIN.values() if s.gym_id == env_id and not s.attributes and not s.make_kwargs), None
    )


def _variables(
    raw: Any, box: spaces.Box, base: TaskSpec | None, env_id: str, where: _Where
) -> tuple[Variable, ...]:
    n = int(box.shape[0])
    low, high = box.low.astype(np.float64), box.high.astype(np.float64)
    if raw is None:
        if base is not None:
            return base.variables
        unbounded = [i for i in range(n) if not (math.isfinite(low[i]) and math.isfinite(high[i]))]
        if unbounded:
            raise where.error(
                "variables", f"{env_id}'s observation component {unbounded[0]} is unbounded "
                f"[{low[unbounded[0]]}, {high[unbounded[0]]}]: add [[variables]] with name, low and high, "
                f"one per component ({n})"
            )  # fmt: skip
        return tuple(Variable(f"x{i}", float(low[i]), float(high[i])) for i in range(n))
    if not isinstance(raw, list) or len(raw) != n:
        count = len(raw) if isinstance(raw, list) else raw
        raise where.error(
            "variables", f"{env_id} observes {n} components; give {n} [[variables]], not {count!r:.40}"
        )
    out = []
    for i, table in enumerate(raw):
        key = f"[[variables]] #{i + 1}"
        table = _table(table, key, where)
        extra = [k for k in table if k not in VARIABLE_KEYS]
        if extra:
            raise where.error(f"{key}.{extra[0]}", f"unknown key; a variable has {', '.join(VARIABLE_KEYS)}")
        if "name" not in table:
            raise where.error(f"{key}.name", 'missing: add name = "..."')
        name = _text(table["name"], f"{key}.name", where)
        lo = _number(table["low"], f"{key}.low", where) if "low" in table else float(low[i])
        hi = _number(table["high"], f"{key}.high", where) if "high" in table else float(high[i])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise where.error(
                key, f"variable {name}: {env_id}'s observation bound is [{lo}, {hi}]: give low and high"
            )
        period = table.get("period")
        out.append(
            Variable(
                name, lo, hi, _text(table.get("unit", ""), f"{key}.unit", where),
                None if period is None else _number(period, f"{key}.period", where),
            )
        )  # fmt: skip
    return tuple(out)


def _build(
    where: _Where,
    *,
    task_id: str,
    env_id: str,
    description: str,
    max_episode_steps: Any,
    discount: Any,
    success: Any,
    actions: Any,
    make_kwargs: dict[str, Any],
    attributes: dict[str, Any],
    reward: tuple[float, float] | None,
    variables: Any,
) -> TaskSpec:
    if not ID.fullmatch(task_id):
        raise where.error("id", f"{task_id!r}: use letters, digits and '-' (e.g. my-task)")
    box, n_actions, limit, reward_range = _spaces(env_id, make_kwargs, where)
    base = as_registered(env_id) if not make_kwargs else None  # make arguments may change anything
    if max_episode_steps is None:
        max_episode_steps = limit if base is None else base.max_episode_steps
        if max_episode_steps is None:
            raise where.error("max_episode_steps", f"{env_id} is registered without a step limit; give one")
    steps = _whole(max_episode_steps, "max_episode_steps", where)
    if actions is None:
        names = base.action_names if base is not None else tuple(f"a{i}" for i in range(n_actions))
    elif not isinstance(actions, list) or len(actions) != n_actions:
        raise where.error(
            "actions", f"{env_id} has {n_actions} actions; give {n_actions} names in index order"
        )
    else:
        names = tuple(_text(a, f"actions[{i}]", where) for i, a in enumerate(actions))
    if reward is None:
        reward = _default_reward(base, reward_range, where)
    gamma = _number(discount, "discount", where) if discount is not None else (base.discount if base else 1.0)
    rule = success if success is not None else (base.success if base else "terminated")
    if rule not in SUCCESS_RULES:
        raise where.error("success", f"is {rule!r}, not one of {', '.join(map(repr, SUCCESS_RULES))}")
    spec = TaskSpec(
        id=task_id,
        gym_id=env_id,
        variables=_variables(variables, box, base, env_id, where),
        actions=tuple(Action(a) for a in names),
        max_episode_steps=steps,
        reward_range=reward,
        discount=gamma,
        success=rule,
        goal=base.goal if base is not None and variables is None else None,
        make_kwargs=tuple(sorted(make_kwargs.items())),
        attributes=tuple(attributes.items()),
        family=gymnasium_families.family_of(env_id),
        description=description,
    )
    problem = check_spec(spec)
    if problem:
        raise where.error("", problem)
    builtin = BUILTIN.get(task_id)
    if builtin is not None and builtin != spec:
        raise where.error(
            "id",
            f"{task_id} is a built-in task (timbrel tasks) and this file describes another; "
            "choose another id",
        )
    return builtin or spec


def _default_reward(base: TaskSpec | None, found: Any, where: _Where) -> tuple[float, float]:
    if base is not None:
        return base.reward_range
    try:
        low, high = (float(x) for x in found)
    except (TypeError, ValueError):
        low = high = math.inf
    if not (math.isfinite(low) and math.isfinite(high)):
        raise where.error(
            "reward",
            "missing: the environment does not say the range of one step's reward; add [reward] with low "
            "and high",
        )
    return low, high
