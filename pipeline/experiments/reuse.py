"""Finished trials shared between experiments: the same trial is never run twice in one results folder.

The paper's figures repeat conditions: Figure 3's Fitted R-MAX, and the "No
transfer" line of Figures 4a, 5a and 5b, are one condition (mc3d, Fitted
R-MAX, the paper's parameters, 1000 episodes); Figure 4a's TIMBREL from 100
source episodes is also a line of Figure 5a. A trial is the same trial when
its condition matches in everything but the label (task, agent, options,
episodes, source, mapping) and its seed matches. Before running a trial,
`reuse_twin` looks for such a finished twin in the other experiments' folders
under the same results folder and copies it (table, done marker, which
says where it came from, and a searched mapping's files), instead of running it again.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from pipeline.experiments.settings import SEARCH_FILES
from pipeline.experiments.table import write_json, write_parquet
from pipeline.experiments.trials import TrialJob


def _identity(fingerprint: dict[str, Any]) -> dict[str, Any]:
    """What makes two conditions the same trial recipe: everything but the label."""
    return {k: v for k, v in fingerprint.items() if k != "label"}


def find_twin(job: TrialJob) -> Path | None:
    """The done marker of a finished trial elsewhere under the results folder with job's recipe and seed."""
    root = job.folder.parent.parent
    wanted = _identity(job.condition.fingerprint())
    name = job.path(".json").name
    for marker_path in sorted(root.glob(f"*/*/{name}")):
        if marker_path.parent == job.folder:
            continue
        try:
            marker = json.loads(marker_path.read_text())
            same = _identity(marker["condition"]) == wanted and marker["seed"] == job.seed
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError, OSError):
            continue  # not a done marker: someone else's file, never ours to reuse
        if same and marker_path.with_suffix(".parquet").exists():
            return marker_path
    return None


def reuse_twin(job: TrialJob) -> bool:
    """Copy a finished twin of `job` into its folder (table, then done marker); False if there is none."""
    twin = find_twin(job)
    if twin is None:
        return False
    marker = json.loads(twin.read_text())
    marker["condition"] = job.condition.fingerprint()
    marker["reused_from"] = str(twin.parent.relative_to(job.folder.parent.parent))
    table = pq.read_table(twin.with_suffix(".parquet"))
    metadata = {b"timbrel.trial": json.dumps(marker, default=str).encode()}
    job.folder.mkdir(parents=True, exist_ok=True)
    write_parquet(table.replace_schema_metadata(metadata), job.path(".parquet"))
    for name in SEARCH_FILES:  # a searched mapping's table and file (`auto_mapping.py`), if it has them
        if twin.with_suffix(f".{name}").is_file():
            shutil.copyfile(twin.with_suffix(f".{name}"), job.path(f".{name}"))
    write_json(marker, job.path(".json"))
    return True
