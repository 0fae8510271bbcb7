"""Agents: Fitted R-MAX, Sarsa(lambda)/CMAC and simple fixed policies, behind one interface."""

from pipeline.agents.kernel_cache import keyed_numba_cache

with keyed_numba_cache():  # every module with kernels is imported here, before any other can be
    from pipeline.agents import (  # noqa: F401
        acting,
        buckets,
        compact,
        farindex,
        grid,
        jumps,
        own_instances,
        planner,
        rebuild,
        rows,
        tiles,
        topk,
    )
    from pipeline.agents import fitted_rmax as _fitted_rmax  # noqa: F401  (registers its agent)
    from pipeline.agents import sarsa as _sarsa  # noqa: F401  (registers its agents)
    from pipeline.agents import simple as _simple  # noqa: F401  (registers its agents)

from pipeline.agents.base import AGENTS, make_agent, register_agent
from pipeline.core.agent import Agent, Transition

__all__ = ["AGENTS", "Agent", "Transition", "make_agent", "register_agent"]
