"""How often the mapping search ranks the right mapping first, seed by seed (docs/mappings.md).

For each task pair and seed: record a source of 100 Fitted R-MAX episodes
(a new one per seed, as the paper's trials have), run Fitted R-MAX alone on
the target for the most target episodes asked, and search from the first 1,
2 and 5 of those episodes (learning is on-line and seeded, so the first
episode of a 5-episode run is a 1-episode run). One JSON file per pair and
seed is the done marker: a rerun skips it, and `report` builds the tables
from those files alone.

    timbrel mapping study --out datasets/results/mappings --seeds 12 --workers 2
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.experiments.target_data import learn_alone, run_alone
from pipeline.tasks import get_spec
from pipeline.transfer.search import SearchResult, search_mappings


@dataclass(frozen=True)
class Pair:
    """A source and target task, and the mapping the search should rank first (None: no single answer)."""

    source: str
    target: str
    right: tuple[tuple[tuple[str, str], ...], tuple[tuple[str, str], ...]] | None
    """(variable pairs, action pairs) of the right alternative, as `AlternativeScore` holds them."""

    @property
    def name(self) -> str:
        return f"{self.source}_to_{self.target}"


IDENTITY_2D = (
    (("x", "x"), ("x_dot", "x_dot")),
    (("left", "left"), ("neutral", "neutral"), ("right", "right")),
)
PAIRS = {
    p.name: p
    for p in (
        Pair("mc2d-standard", "mc2d-highpower", IDENTITY_2D),
        Pair("mc2d-standard", "mc3d", None),
    )
}
"""The studied pairs by name: one with one right answer (the identity), and the paper's."""

TARGET_EPISODES = (1, 2, 5)
SOURCE_EPISODES = 100
SOURCE_SEED_OFFSET = 1000
"""Source seeds are 1000 + seed, so that no source shares a seed with its target run."""


def _row(result: SearchResult, pair: Pair, episodes: int) -> dict[str, Any]:
    best, runner_up = result.ranked[0], result.runner_up
    right = None if pair.right is None else (best.pairs, best.actions) == pair.right
    return {
        "target_episodes": episodes,
        "target_instances": result.target_instances,
        "scored": result.scored,
        "null_error": result.null_error,
        "best": {"alternative": dict(best.pairs), "actions": dict(best.actions), "error": best.error},
        "kept": [
            {"alternative": dict(a.pairs), "actions": dict(a.actions), "error": a.error} for a in result.kept
        ],
        "right": right,
        "margin": result.margin(),
        "runner_up": None if runner_up is None else dict(runner_up.pairs),
        "ranked": [
            {
                "alternative": dict(a.pairs),
                "actions": dict(a.actions),
                "error": a.error,
                "unpredicted": a.unpredicted,
                "action_margin": a.action_margin(),
            }
            for a in result.ranked
        ],
    }


def run_seed(pair_name: str, seed: int, folder: Path) -> Path:
    """Study one pair and seed; its JSON file (written once, atomically)."""
    pair = PAIRS[pair_name]
    out = folder / pair.name / f"seed-{seed}.json"
    if out.exists():
        return out
    start = time.perf_counter()
    src_seed = SOURCE_SEED_OFFSET + seed
    source = learn_alone(get_spec(pair.source), SOURCE_EPISODES, src_seed)
    target_task = get_spec(pair.target)
    target = run_alone(target_task, max(TARGET_EPISODES), seed)
    rows = []
    for episodes in TARGET_EPISODES:
        t0 = time.perf_counter()
        result = search_mappings(source, target.first_episodes(target_task, episodes))
        rows.append({**_row(result, pair, episodes), "search_seconds": time.perf_counter() - t0})
    record = {
        "pair": pair.name,
        "seed": seed,
        "source_seed": src_seed,
        "source_instances": source.n,
        "rows": rows,
        "seconds": time.perf_counter() - start,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out)
    return out


def run_study(folder: Path, seeds: int, workers: int = 1, pairs: Sequence[str] = tuple(PAIRS)) -> list[Path]:
    """Every pair and seed not done yet, on up to `workers` processes; the JSON files."""
    jobs = [(p, s) for p in pairs for s in range(seeds)]
    if workers <= 1:
        return [run_seed(p, s, folder) for p, s in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, 2)) as pool:
        return list(pool.map(run_seed, [p for p, _ in jobs], [s for _, s in jobs], [folder] * len(jobs)))
