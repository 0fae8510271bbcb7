"""`timbrel bench mapping`: the mapping search against the joint search its decomposition avoids.

The source is Fitted R-MAX's first 100 episodes on `mc2d-standard` (20 with
`--quick`), the target data one episode of Fitted R-MAX alone on `mc3d`,
both in memory. The baseline scores every joint mapping (an alternative of
χ_S with a whole action table) on every target instance, as a search that
does not decompose must; it finds the same best mapping.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from pipeline.bench.table import BenchConfig, BenchRow, Spread, register_bench
from pipeline.bench.transfer import record
from pipeline.experiments.target_data import learn_alone
from pipeline.tasks import get_spec
from pipeline.transfer.search import (
    SearchConfig,
    _errors,
    _Source,
    _Target,
    candidate_alternatives,
    search_mappings,
)
from pipeline.transfer.source import SourceInstances

SOURCE_TASK, TARGET_TASK = "mc2d-standard", "mc3d"


def joint_search(source: SourceInstances, target: SourceInstances, cfg: SearchConfig) -> tuple[float, int]:
    """The best mean error over every joint mapping, and how many joint mappings were scored."""
    tgt = _Target(target)
    sources = [_Source(source, a) for a in range(source.task.n_actions)]
    by_action = [np.flatnonzero(tgt.action == a) for a in range(target.task.n_actions)]
    best, scored = np.inf, 0
    for pairs in candidate_alternatives(source.task, target.task):
        cols = tuple((target.task.index(t), source.task.index(s)) for t, s in pairs)
        for table in itertools.product(range(source.task.n_actions), repeat=target.task.n_actions):
            total = sum(
                float(_errors(tgt, rows, sources[a_s], cols, cfg)[0].sum())
                for rows, a_s in zip(by_action, table, strict=True)
            )
            best, scored = min(best, total / target.n), scored + 1
    return best, scored


@register_bench("mapping")
def bench_mapping(cfg: BenchConfig) -> list[BenchRow]:
    episodes = 20 if cfg.quick else 100
    source = record(SOURCE_TASK, "fitted-rmax", episodes, cfg.seed, progress=cfg.progress)
    target = learn_alone(get_spec(TARGET_TASK), 1, cfg.seed)
    search = SearchConfig()
    times = []
    for _ in range(3):
        start = time.perf_counter()
        result = search_mappings(source, target, search)
        times.append(time.perf_counter() - start)
    start = time.perf_counter()
    best, joint = joint_search(source, target, search)
    t_joint = time.perf_counter() - start
    same = np.isclose(best, result.ranked[0].error)
    return [
        BenchRow(
            "mapping",
            f"search {SOURCE_TASK}->{TARGET_TASK}, {episodes} src ep., 1 tgt ep.",
            float(np.median(times)),
            t_joint,
            "s",
            f"joint search ({joint:,} mappings)",
            False,
            f"goal <= 5 s; {result.scored} candidates scored, {source.n:,} source and {target.n} target "
            f"instances; same best error: {'yes' if same else 'NO'}",
            Spread.of(times),
        )
    ]
