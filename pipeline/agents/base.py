"""The agent registry: `make_agent(name, task, seed, options, source)` builds any registered learner."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from pipeline.core.agent import Agent
from pipeline.core.instances import InstanceSource
from pipeline.tasks.spec import TaskSpec


class AgentFactory(Protocol):
    """Builds an agent for a task from a seed, options (its config fields) and an instance source."""

    def __call__(
        self,
        task: TaskSpec,
        seed: int,
        options: Mapping[str, Any] | None = None,
        source: InstanceSource | None = None,
    ) -> Agent: ...


AGENTS: dict[str, AgentFactory] = {}
"""Registry of agents by name; each module adds its own entry."""


def register_agent(name: str) -> Callable[[AgentFactory], AgentFactory]:
    """Decorator that adds a factory to `AGENTS` under `name`."""

    def add(factory: AgentFactory) -> AgentFactory:
        AGENTS[name] = factory
        return factory

    return add


def make_agent(
    name: str,
    task: TaskSpec,
    seed: int,
    options: Mapping[str, Any] | None = None,
    source: InstanceSource | None = None,
) -> Agent:
    """Build the agent registered as `name`, or a `ValueError` listing the names.

    `options` are the agent's config fields by name (unknown names are an
    error of the agent's); `source` supplies extra instances (TIMBREL) to
    agents that can use them, and is an error for the others.
    """
    try:
        factory = AGENTS[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(sorted(AGENTS))}") from None
    return factory(task, seed, options, source)


def no_options(name: str, options: Mapping[str, Any] | None, source: InstanceSource | None) -> None:
    """Refuse options and sources for an agent that takes neither."""
    if options:
        raise ValueError(f"agent {name!r} takes no options, got {', '.join(options)}")
    if source is not None:
        raise ValueError(f"agent {name!r} cannot use source instances (only fitted-rmax can)")


def typed_options(defaults: Any, options: Mapping[str, Any], agent: str) -> dict[str, Any]:
    """`options` converted to the types of the config `defaults`' fields (`--set` gives strings).

    A value that is not of its field's kind is a `ValueError` naming the field; the ranges (finite,
    positive, ...) are the config's own `__post_init__` checks.
    """
    typed: dict[str, Any] = {}
    for name, value in options.items():
        kind = type(getattr(defaults, name))
        try:
            if kind is bool and isinstance(value, str):
                typed[name] = {"true": True, "1": True, "false": False, "0": False}[value.strip().lower()]
            else:
                typed[name] = kind(value)
            if kind is int and not -(2**63) <= typed[name] < 2**63:  # the kernels' int64
                raise ValueError(value)
        except (KeyError, TypeError, ValueError):
            expected = {int: "a whole number below 2**63", float: "a number", bool: "true or false"}.get(
                kind, kind.__name__
            )
            raise ValueError(f"bad {agent} option {name}={value!r}: expected {expected}") from None
    return typed


def memory_bytes() -> int | None:
    """This machine's physical memory in bytes (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(needed: int, what: str, advice: str) -> None:
    """Refuse, before allocating, tables larger than this machine's memory (they would swap or hang)."""
    total = memory_bytes()
    if total is not None and needed > total:
        raise ValueError(
            f"{what} needs about {_size(needed)} of memory, more than this machine's {_size(total)}: {advice}"
        )


def _size(n: int) -> str:
    return f"{n / 2**30:,.1f} GiB" if n >= 2**30 else f"{n / 2**20:,.1f} MiB"
