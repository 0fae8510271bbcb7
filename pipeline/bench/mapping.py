"""`timbrel bench mapping`: the mapping search against the joint search its decomposition avoids.

The source is Fitted R-MAX's first 100 episodes on `mc2d-standard` (20 with
`--quick`), the target data one episode of Fitted R-MAX alone on `mc3d`,
both in memory. The baseline scores every joint mapping (an alternative of
χ_S with a whole action table) on every target instance, as a search that
does not decompose must; it finds the same best mapping.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.bench.table import BenchConfig, BenchRow, Spread, register_bench
from pipeline.bench.transfer import record
from pipeline.experiments.target_data import learn_alone
from pipeline.tasks import get_spec
from pipeline.transfer.search import SearchConfig, joint_search, search_mappings

SOURCE_TASK, TARGET_TASK = "mc2d-standard", "mc3d"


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
