"""The bottom layer: the run loop and the small protocols every stage shares.

from pipeline.core import run_trial
for result in run_trial(env, agent, episodes=10, seed=0):
    print(result.episode, result.steps, result.success)
"""

from pipeline.core.agent import Agent, Transition
from pipeline.core.instances import InstanceSource, Neighbours
from pipeline.core.loop import EpisodeResult, RunHook, run_episode, run_trial

__all__ = [
    "Agent",
    "EpisodeResult",
    "InstanceSource",
    "Neighbours",
    "RunHook",
    "Transition",
    "run_episode",
    "run_trial",
]
