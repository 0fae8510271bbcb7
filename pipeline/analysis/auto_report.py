"""The report of an experiment whose conditions search their mapping (`mapping="auto"`): the figure's
report, then what each trial chose.

For every trial of a searching condition, from its `trial-k.mapping-search.json` (the ranked table the
run kept): the kept alternatives with their action tables, whether that is the mapping the condition's
baseline transfers through (the built-in one for the two tasks, the paper's Table 1 for mc3d), the
episodes learnt alone before the search, the share of the no-change error the best explains and the
margin to the best alternative not kept.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline import tasks
from pipeline.analysis.report import analyse
from pipeline.experiments.paper import Experiment
from pipeline.experiments.settings import SEARCH_FILES
from pipeline.experiments.trials import Condition
from pipeline.transfer import find_mapping

Alternatives = frozenset[tuple[frozenset[tuple[str, str]], tuple[tuple[str, str], ...]]]


def _builtin(source: str, target: str) -> Alternatives | None:
    """The built-in mapping's alternatives, each with its action table; None where there is none."""
    try:
        m = find_mapping(tasks.get_spec(source), tasks.get_spec(target))
    except ValueError:
        return None
    return frozenset((frozenset(alt.pairs), m.actions_of(j)) for j, alt in enumerate(m.alternatives))


def _chosen(table: dict[str, Any]) -> tuple[Alternatives, str]:
    """The kept alternatives of a ranked table, as a set and as text."""
    kept = table["ranked"][: len(table["kept"])]  # the kept ones are the best ranked
    found = frozenset((frozenset(alt["alternative"].items()), tuple(alt["actions"].items())) for alt in kept)
    text = "; ".join(
        ", ".join(f"{t}->{s}" for t, s in alt["alternative"].items())
        + " (" + ", ".join(f"{t}->{s}" for t, s in alt["actions"].items()) + ")"
        for alt in kept
    )  # fmt: skip
    return found, text


def chosen_rows(condition: Condition, folder: Path, trials: int) -> list[str]:
    """Markdown rows, one per finished trial of a searching condition: what its search chose."""
    name = SEARCH_FILES[0]
    rows = []
    for k in range(trials):
        marker, path = folder / f"trial-{k:02d}.json", folder / f"trial-{k:02d}.{name}"
        if not marker.exists() or not path.exists():
            continue
        table = json.loads(path.read_text())
        found, text = _chosen(table)
        builtin = _builtin(table["source_task"], table["target_task"])
        same = "?" if builtin is None else "yes" if found == builtin else "no"
        ranked, null = table["ranked"], table["null_error"]
        best = ranked[0]["error"]
        n_kept = len(table["kept"])
        margin = (
            f"{(ranked[n_kept]['error'] - best) / null:.1%}" if len(ranked) > n_kept and null > 0 else "-"
        )
        explained = f"{1 - best / null:.1%}" if null > 0 else "-"
        seed = json.loads(marker.read_text())["seed"]
        episodes = condition.mapping_episodes or 1
        rows.append(f"| {k} | {seed} | {episodes} | {text} | {same} | {explained} | {margin} |")
    return rows


def analyse_auto(exp: Experiment, folder: Path, conditions: tuple[Condition, ...], trials: int) -> Path:
    """The figure's report (`report.analyse`), then a table of the mappings each searching trial chose."""
    path = analyse(exp, folder, conditions, trials)
    lines = [
        "",
        "## The mappings the trials chose",
        "",
        "Each searching trial learnt alone for its first episode(s), ranked every candidate mapping on them "
        "(`timbrel mapping search`'s scores) and transferred through the kept alternatives from then on. "
        "*Built-in*: the kept alternatives, each with its action table, are the built-in mapping's (for "
        "mc2d-standard -> mc3d the paper's Table 1). *Explains*: the share of the no-change error the best "
        "alternative removes; *margin*: how much more of it the best alternative not kept leaves.",
        "",
    ]
    for condition in (c for c in conditions if c.searches):
        rows = chosen_rows(condition, folder / condition.slug, trials)
        lines += [
            f"**{condition.label}** ({len(rows)} trial{'s' if len(rows) != 1 else ''})",
            "",
            "| trial | seed | episodes alone | chosen (actions) | built-in | explains | margin |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    with path.open("a", encoding="utf-8") as f:
        f.write("\n".join(lines))
    return path
