"""Fitted R-MAX (Jong & Stone 2007) with TIMBREL's source instances (Taylor, Jong & Stone 2008).

Start with `reference.py`, the plain NumPy learner that reads like the paper's
Algorithm 1 (tests only: `tests/agents/test_reference.py` holds the fast
modules to it); the other modules are its fast form:

- `config.py`: `FittedRMaxConfig` and its presets;
- `agent.py`: the registered `fitted-rmax` agent (act, observe, plan);
- `model.py`: the fitted model (instances per action, rows, source instances);
- `averager.py`, `buckets.py`, `own_instances.py`, `source_pool.py`, `topk.py`:
  the instance averager phi^S and its nearest-first queries;
- `grid.py`, `rows.py`, `compact.py`, `rebuild.py`: the state sample X, the
  value averager phi^X and the model's rows over it;
- `planner.py`, `influence.py`, `farindex.py`, `jumps.py`: planning on the
  fitted MDP;
- `acting.py`: Q at the continuous state the agent acts in;
- `guard.py`: the negative-transfer guard;
- `plain.py`: the named structures as the compiled calls from Python take them;
- `memory.py`, `value_grid.py`: a grid's memory before allocation, the value for drawing.
"""

# The kernels' modules first, in the order their kernels call each other (the agents' package
# imports this one inside its keyed numba cache).
from pipeline.agents.fitted_rmax import (  # noqa: F401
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
    topk,
)
from pipeline.agents.fitted_rmax import agent as _agent  # noqa: F401  (registers `fitted-rmax`)
from pipeline.agents.fitted_rmax.agent import FittedRMaxAgent
from pipeline.agents.fitted_rmax.config import FittedRMaxConfig

__all__ = ["FittedRMaxAgent", "FittedRMaxConfig"]
