"""Agents: Fitted R-MAX (`fitted_rmax/`), Sarsa(lambda)/CMAC and fixed policies, behind one registry."""

from pipeline.agents.kernel_cache import keyed_numba_cache

with keyed_numba_cache():  # every module with kernels is imported here, before any other can be
    from pipeline.agents import fitted_rmax as _fitted_rmax  # noqa: F401  (registers its agent)
    from pipeline.agents import sarsa as _sarsa  # noqa: F401  (registers its agents)
    from pipeline.agents import simple as _simple  # noqa: F401  (registers its agents)
    from pipeline.agents import tiles as _tiles  # noqa: F401

from pipeline.agents.base import AGENTS, make_agent, register_agent
from pipeline.core.agent import Agent, Transition

__all__ = ["AGENTS", "Agent", "Transition", "make_agent", "register_agent"]
