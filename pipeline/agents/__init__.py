"""Agents: Fitted R-MAX, Sarsa(lambda)/CMAC and simple fixed policies, behind one interface."""

from pipeline.agents import sarsa as _sarsa  # noqa: F401  (registers its agents)
from pipeline.agents import simple as _simple  # noqa: F401  (registers its agents)
from pipeline.agents.base import AGENTS, Agent, Transition, make_agent, register_agent

__all__ = ["AGENTS", "Agent", "Transition", "make_agent", "register_agent"]
