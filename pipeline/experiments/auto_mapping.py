"""`--mapping auto`: learn alone for a few episodes, search the mapping from them, then transfer through it.

`AutoMapping` wraps a learner that can take a source mid-run (Fitted
R-MAX's `take_source`). For its first `episodes` episodes the learner learns
alone and every transition is kept; at the end of the last of them every
candidate mapping is ranked on those transitions
(`pipeline.transfer.search.search_mappings`, the averager's settings of the
learner's own config), the source is indexed through the kept alternatives
(the file `timbrel mapping search --out` would write) and the index is handed
to the learner, which transfers from then on. The episodes alone are the
run's first episodes: the table counts them.

The wrapper is the agent the runner checkpoints: a run killed before the
switch resumes with the transitions seen so far, one killed after it with the
chosen mapping (the switch happens once). `MappingFiles` is the run hook that
writes the ranked table and the chosen mapping beside the run's table and
says in one line which was chosen.
"""

from __future__ import annotations

import json
import os
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.core.agent import Agent, Transition
from pipeline.core.loop import EpisodeResult
from pipeline.experiments.settings import AUTO, DEFAULT_MAPPING_EPISODES, SEARCH_FILES
from pipeline.experiments.target_data import Collect
from pipeline.tasks.spec import TaskSpec
from pipeline.transfer import IndexConfig, SourceIndex, SourceInstances
from pipeline.transfer.mapping import parse_mapping
from pipeline.transfer.search import SearchConfig, search_mappings

TABLE_FILE, MAPPING_FILE = SEARCH_FILES


@dataclass(frozen=True)
class Chosen:
    """What the search chose, and when."""

    after: int
    """Episodes learnt alone before it."""
    label: str
    """The kept alternatives, each with its action table: `x->x, x_dot->x_dot (left->left, ...)`."""
    table: dict[str, Any]
    """The ranked table (`SearchResult.to_dict`)."""
    mapping: str
    """The chosen mapping as a mapping file (the built-in format)."""


class AutoMapping:
    """A learner that learns alone for `episodes` episodes, then transfers through the mapping it searched."""

    def __init__(
        self,
        agent: Agent,
        task: TaskSpec,
        source: SourceInstances,
        episodes: int = DEFAULT_MAPPING_EPISODES,
        index: IndexConfig | None = None,
    ) -> None:
        if not callable(getattr(agent, "take_source", None)):
            raise ValueError(
                f"--mapping auto needs a learner that can take a source mid-run (fitted-rmax); agent "
                f"{agent.name!r} cannot"
            )
        if episodes < 1:
            raise ValueError(
                f"--mapping-episodes must be at least 1 (episodes alone before the search): {episodes}"
            )
        cfg = getattr(agent, "cfg", None)
        self.search = SearchConfig.of_learner(cfg) if isinstance(cfg, FittedRMaxConfig) else SearchConfig()
        self.agent, self.task, self.source, self.episodes = agent, task, source, episodes
        self.index = index or IndexConfig()
        self.name = agent.name
        self.chosen: Chosen | None = None
        self._seen: Collect | None = Collect()
        self._done = 0

    # --- Agent protocol: the learner's, and the switch at the end of the last episode alone -----------
    def act(self, state: np.ndarray) -> int:
        return self.agent.act(state)

    def observe(self, transition: Transition) -> None:
        if self._seen is not None:
            self._seen.on_transition(self._done, 0, transition)
        self.agent.observe(transition)

    def end_episode(self) -> dict[str, float]:
        stats = self.agent.end_episode()
        self._done += 1
        if self._seen is not None and self._done >= self.episodes:
            self._switch(self._seen)
        return stats

    def params(self) -> dict[str, Any]:
        chosen = {} if self.chosen is None else {"mapping_chosen": self.chosen.label}
        return {**self.agent.params(), "mapping": AUTO, "mapping_episodes": self.episodes, **chosen}

    def guard_note(self) -> str | None:
        note = getattr(self.agent, "guard_note", None)
        return note() if callable(note) else None

    def value_snapshot(self) -> Any:
        return self.agent.value_snapshot()  # type: ignore[attr-defined]

    # --- the search ---------------------------------------------------------------------------------
    def _switch(self, seen: Collect) -> None:
        """Search the mapping from the episodes so far, give the learner the source through it."""
        start = time.perf_counter()
        origin = f"the first {self._done} episode(s) on {self.task.id}"
        result = search_mappings(self.source, seen.instances(self.task, origin), self.search)
        seconds = time.perf_counter() - start
        comment = (
            f"Inter-task mapping {result.source.id} -> {result.target.id}, chosen by --mapping auto after\n"
            f"{self._done} episode(s) alone: {result.scored} candidates scored on {result.target_instances} "
            f"target\ninstances; kept {len(result.kept)} alternative(s), each with its own best action table."
        )
        text = result.mapping_file(comment)
        mapping = parse_mapping(tomllib.loads(text), result.source, result.target, "the chosen mapping")
        self.agent.take_source(SourceIndex(mapping, self.source, self.index))  # type: ignore[attr-defined]
        label = "; ".join(
            f"{alt.label} ({', '.join(f'{t}->{s}' for t, s in alt.actions)})" for alt in result.kept
        )
        self.chosen = Chosen(self._done, label, result.to_dict(seconds), text)
        self._seen = None  # the transitions are no longer needed (nor checkpointed)


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class MappingFiles:
    """A run hook: once the search has chosen, write its ranked table and mapping and say what it chose.

    `stem` prefixes the file names (`trial-00.` in an experiment's condition folder, nothing in a
    `learn` run folder). A resumed run writes them again (the same content) at its first episode.
    """

    def __init__(self, folder: Path, stem: str = "", say: bool = True) -> None:
        self.table, self.mapping = folder / f"{stem}{TABLE_FILE}", folder / f"{stem}{MAPPING_FILE}"
        self.say = say
        self._written = False

    def on_transition(self, episode: int, step: int, transition: object) -> None:
        pass

    def on_episode_end(self, result: EpisodeResult, agent: Agent) -> None:
        chosen = getattr(agent, "chosen", None)
        if self._written or not isinstance(chosen, Chosen):
            return
        _write(self.table, json.dumps(chosen.table, indent=1) + "\n")
        _write(self.mapping, chosen.mapping)
        self._written = True
        if self.say:
            print(
                f"timbrel: mapping auto, after {chosen.after} episode(s) alone: chose {chosen.label} "
                f"(ranked table {self.table}, mapping {self.mapping})",
                file=sys.stderr,
            )
