"""The agent registry: `make_agent(name, task, seed, options, source)` builds any registered learner."""

from __future__ import annotations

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
