"""Inter-task mappings as data: which source action and variables stand for which target ones.

A mapping file (TOML) names a source task, a target task, the action mapping
χ_A (every target action -> a source action) and one or more alternatives of
the state-variable mapping χ_S (target variable -> source variable), all by
name. An alternative may carry its own action table (`[state_alternatives.actions]`
after its `[[state_alternatives]]`), which replaces the top-level `[actions]`
for it; the top-level table may then be left out. Loading checks it against
both tasks' `TaskSpec`s and turns names into column and action indices once;
nothing downstream looks at names again.

Built-in mappings ship in `pipeline/transfer/mappings/`, one file per task
pair named `SOURCE_to_TARGET.toml`; `find_mapping` picks one from the two
`TaskSpec`s. A file of the same form can be passed instead.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core import files
from pipeline.tasks.spec import TaskSpec

BUILTIN_PACKAGE = "pipeline.transfer.mappings"
"""Package whose `*.toml` files are the built-in mappings."""

_KEYS = ("source_task", "target_task", "actions", "state_alternatives")


@dataclass(frozen=True)
class StateAlternative:
    """One alternative of χ_S, resolved to column indices of both tasks' state vectors."""

    pairs: tuple[tuple[str, str], ...]
    """(target variable, source variable) pairs, in the file's order."""
    target_columns: np.ndarray
    """(p,) int: target-state columns of the mapped target variables."""
    source_columns: np.ndarray
    """(p,) int: source-state columns they map onto, same order."""
    action_pairs: tuple[tuple[str, str], ...] = ()
    """This alternative's own χ_A, (target action, source action) in target action order; empty where it
    uses the mapping's `[actions]`."""

    @property
    def label(self) -> str:
        """E.g. `y->x, y_dot->x_dot`."""
        return ", ".join(f"{t}->{s}" for t, s in self.pairs)


@dataclass(frozen=True)
class InterTaskMapping:
    """χ_A and the alternatives of χ_S between one source task and one target task."""

    source: TaskSpec
    """The source task (whose instances are translated)."""
    target: TaskSpec
    """The target task (that the translated instances are for)."""
    action_pairs: tuple[tuple[str, str], ...]
    """The top-level χ_A: (target action, source action) for every target action, in target action order;
    empty where every alternative has its own."""
    alternatives: tuple[StateAlternative, ...]
    """The alternatives of χ_S; each one yields its own translated instances."""
    origin: str
    """The file it was read from (for messages)."""

    def actions_of(self, alternative: int) -> tuple[tuple[str, str], ...]:
        """The χ_A that alternative number `alternative` uses: its own table, else the top-level one."""
        return self.alternatives[alternative].action_pairs or self.action_pairs

    def source_action(self, target_action: int, alternative: int = 0) -> int:
        """χ_A as indices: the source action index standing for `target_action` in an alternative."""
        if not 0 <= target_action < self.target.n_actions:
            raise ValueError(
                f"target action {target_action} out of range for task {self.target.id!r} "
                f"(0..{self.target.n_actions - 1})"
            )
        return self.source.action_index(self.actions_of(alternative)[target_action][1])

    def target_actions_of(self, source_action: int) -> tuple[str, ...]:
        """Names of the target actions that χ_A maps onto `source_action` in some alternative."""
        name = self.source.action_names[source_action]
        found = {t for j in range(len(self.alternatives)) for t, s in self.actions_of(j) if s == name}
        return tuple(a for a in self.target.action_names if a in found)


def _where(path: str, entry: str) -> str:
    return f"mapping {path}: {entry}"


def _check_names(table: dict[str, Any], path: str, section: str) -> None:
    for key, value in table.items():
        if not isinstance(value, str):
            raise ValueError(_where(path, f"{section} {key} = {value!r}: the value must be a name in quotes"))


def _resolve_actions(
    table: Any, source: TaskSpec, target: TaskSpec, path: str, section: str = "[actions]"
) -> tuple[tuple[str, str], ...]:
    if not isinstance(table, dict) or not table:
        raise ValueError(_where(path, f'{section} must be a table of target action = "source action"'))
    _check_names(table, path, section)
    for t_name, s_name in table.items():
        if t_name not in target.action_names:
            raise ValueError(
                _where(
                    path,
                    f"{section} {t_name}: target task {target.id!r} has no action {t_name!r}; "
                    f"it has {', '.join(target.action_names)}",
                )
            )
        if s_name not in source.action_names:
            raise ValueError(
                _where(
                    path,
                    f"{section} {t_name} = {s_name!r}: source task {source.id!r} has no action "
                    f"{s_name!r}; it has {', '.join(source.action_names)}",
                )
            )
    missing = [a for a in target.action_names if a not in table]
    if missing:
        raise ValueError(
            _where(
                path,
                f"{section}: target action(s) {', '.join(missing)} have no source action; "
                f'add e.g. {missing[0]} = "{source.action_names[0]}"',
            )
        )
    return tuple((a, str(table[a])) for a in target.action_names)


def _resolve_alternative(
    table: Any, number: int, source: TaskSpec, target: TaskSpec, path: str
) -> StateAlternative:
    entry = f"[[state_alternatives]] #{number}"
    if not isinstance(table, dict) or not table:
        raise ValueError(
            _where(path, f'{entry} must be a non-empty table of target variable = "source variable"')
        )
    table = dict(table)
    own_actions: tuple[tuple[str, str], ...] = ()
    if isinstance(table.get("actions"), dict):  # the alternative's own χ_A
        own_actions = _resolve_actions(table.pop("actions"), source, target, path, f"{entry} actions")
        if not table:
            raise ValueError(
                _where(path, f'{entry} maps no state variable; add target variable = "source variable"')
            )
    _check_names(table, path, entry)
    seen: dict[str, str] = {}
    for t_name, s_name in table.items():
        if t_name not in target.variable_names:
            raise ValueError(
                _where(
                    path,
                    f"{entry} {t_name}: target task {target.id!r} has no state variable "
                    f"{t_name!r}; it has {', '.join(target.variable_names)}",
                )
            )
        if s_name not in source.variable_names:
            raise ValueError(
                _where(
                    path,
                    f"{entry} {t_name} = {s_name!r}: source task {source.id!r} has no state "
                    f"variable {s_name!r}; it has {', '.join(source.variable_names)}",
                )
            )
        if s_name in seen:
            raise ValueError(
                _where(
                    path,
                    f"{entry} maps both {seen[s_name]} and {t_name} onto source variable {s_name!r}; "
                    "an alternative must map each source variable at most once",
                )
            )
        seen[s_name] = t_name
        t_var, s_var = target.variables[target.index(t_name)], source.variables[source.index(s_name)]
        if (t_var.low, t_var.high) != (s_var.low, s_var.high):
            raise ValueError(
                _where(
                    path,
                    f"{entry} {t_name} = {s_name!r}: ranges differ (target [{t_var.low}, {t_var.high}], "
                    f"source [{s_var.low}, {s_var.high}]); mapped variables must have the same range",
                )
            )
    pairs = tuple((str(t), str(s)) for t, s in table.items())
    return StateAlternative(
        pairs=pairs,
        target_columns=np.array([target.index(t) for t, _ in pairs], dtype=np.intp),
        source_columns=np.array([source.index(s) for _, s in pairs], dtype=np.intp),
        action_pairs=own_actions,
    )


def _check_tasks(data: dict[str, Any], source: TaskSpec, target: TaskSpec, path: str) -> None:
    unknown = [k for k in data if k not in _KEYS]
    if unknown:
        raise ValueError(_where(path, f"unknown key(s) {', '.join(unknown)}; expected {', '.join(_KEYS)}"))
    for key, spec, what in (
        ("source_task", source, "the source dataset"),
        ("target_task", target, "the target"),
    ):
        if key not in data:
            raise ValueError(_where(path, f'missing {key} = "TASK ID"'))
        if data[key] != spec.id:
            raise ValueError(
                _where(
                    path,
                    f"{key} = {data[key]!r}, but {what} is task {spec.id!r}; "
                    "pass a mapping written for these two tasks",
                )
            )


def parse_mapping(data: dict[str, Any], source: TaskSpec, target: TaskSpec, origin: str) -> InterTaskMapping:
    """Validate parsed TOML against both tasks and resolve every name to an index."""
    _check_tasks(data, source, target, origin)
    raw = data.get("state_alternatives")
    if not isinstance(raw, list) or not raw:
        raise ValueError(_where(origin, "needs at least one [[state_alternatives]] table"))
    alternatives = tuple(_resolve_alternative(t, i + 1, source, target, origin) for i, t in enumerate(raw))
    if "actions" in data or not all(alt.action_pairs for alt in alternatives):
        actions = _resolve_actions(data.get("actions"), source, target, origin)
    else:
        actions = ()
    for i, alt in enumerate(alternatives):
        for j in range(i):
            if set(alt.pairs) == set(alternatives[j].pairs) and (alt.action_pairs or actions) == (
                alternatives[j].action_pairs or actions
            ):
                raise ValueError(
                    _where(
                        origin,
                        f"[[state_alternatives]] #{i + 1} repeats #{j + 1} ({alt.label}); "
                        "each source instance would count twice",
                    )
                )
    return InterTaskMapping(source, target, actions, alternatives, origin)


def load_mapping(path: Path | str, source: TaskSpec, target: TaskSpec) -> InterTaskMapping:
    """Read and validate a mapping file; every problem is a `ValueError` naming the file and entry."""
    path = Path(path)
    found = files.kind(path)
    if found == "missing":
        raise FileNotFoundError(f"mapping {path}: no such file")
    if found != "a file":  # a FIFO would block the read forever
        raise ValueError(f"mapping {path}: {found}, not a TOML file; pass a mapping file with --mapping")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"mapping {path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    deep = files.nesting_problem(text)
    if deep:  # tomllib recurses once per level: refuse before it runs out of stack
        raise ValueError(f"mapping {path}: {deep}; a mapping file is a few flat tables")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"mapping {path}: not valid TOML: {exc}") from None
    return parse_mapping(data, source, target, str(path))


def builtin_path(source: TaskSpec, target: TaskSpec) -> Path | None:
    """Path of the built-in mapping file for this task pair, or None."""
    candidate = resources.files(BUILTIN_PACKAGE) / f"{source.id}_to_{target.id}.toml"
    return Path(str(candidate)) if candidate.is_file() else None


def builtin_pairs() -> tuple[str, ...]:
    """`SOURCE_to_TARGET` names of every built-in mapping."""
    files = resources.files(BUILTIN_PACKAGE).iterdir()
    return tuple(sorted(f.name.removesuffix(".toml") for f in files if f.name.endswith(".toml")))


def find_mapping(source: TaskSpec, target: TaskSpec, path: Path | str | None = None) -> InterTaskMapping:
    """The mapping in `path`, or else the built-in one for `source` -> `target`."""
    if path is not None:
        return load_mapping(path, source, target)
    found = builtin_path(source, target)
    if found is None:
        raise ValueError(
            f"no built-in mapping from task {source.id!r} to task {target.id!r} (built-in: "
            f"{', '.join(builtin_pairs())}); write one and pass it with --mapping FILE"
        )
    return load_mapping(found, source, target)


def _toml_key(name: str) -> str:
    bare = name.replace("_", "").replace("-", "").isalnum() and name.isascii()
    return name if bare else '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_table(pairs: tuple[tuple[str, str], ...]) -> list[str]:
    return [f'{_toml_key(t)} = "{s}"' for t, s in pairs]


def format_mapping(
    source: TaskSpec,
    target: TaskSpec,
    alternatives: tuple[tuple[tuple[tuple[str, str], ...], tuple[tuple[str, str], ...]], ...],
    comment: str = "",
) -> str:
    """A mapping file's text: `alternatives` are (variable pairs, action pairs) of χ_S and χ_A.

    Where every alternative has the same action table it is written once, as
    `[actions]` (the built-in files' form); otherwise each alternative gets its own.
    """
    if not alternatives:
        raise ValueError("a mapping needs at least one state alternative")
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    lines += [f'source_task = "{source.id}"', f'target_task = "{target.id}"', ""]
    shared = len({actions for _, actions in alternatives}) == 1
    if shared:
        lines += ["[actions]", *_toml_table(alternatives[0][1]), ""]
    for pairs, actions in alternatives:
        lines += ["[[state_alternatives]]", *_toml_table(pairs)]
        if not shared:
            lines += ["[state_alternatives.actions]", *_toml_table(actions)]
        lines.append("")
    return "\n".join(lines)
