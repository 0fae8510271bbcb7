"""Mapping search: rank candidate inter-task mappings by how well the translated source predicts the target.

After MASTER (Taylor, Kuhlmann & Stone, AAMAS 2008): given recorded source
instances and a little of the target's own experience, translate the source
through each candidate mapping and keep the one whose translated transitions
best agree with what the target did.

A candidate alternative of χ_S gives each target variable a source variable
of the same range, or none (the variable is then held, as the source index
holds it). For one alternative and one target action a_T, each source action
a_S is scored on its own (the search decomposes, so it scores
alternatives x target actions x source actions candidates, not every joint
mapping): every target instance (x, a_T, r, x') is predicted from the source
instances of a_S nearest to x in the mapped variables, weighed as Fitted
R-MAX's averager weighs them (`exp(-(d / b)^2)`, nearest first, cut at
`min_fraction` of the running sum, below `min_weight` never), and the
prediction is the weighted mean change of the mapped variables (0 for held
ones), reward and termination. Its error is the absolute difference from the
target's own change, each variable in units of the target's root-mean-square
change of that variable, the reward in units of the target's root-mean-square
reward, the termination as 0 or 1, summed. (Absolute, not squared: a few
transitions that are not like the rest, a car stopped by a wall, would
otherwise decide the ranking.) A target instance whose neighbours weigh less than
the exploration threshold cannot be predicted: it costs what that "nothing
changes, no reward, no termination" prediction costs, so a candidate cannot
win by predicting little.

An alternative's score is the mean error over all target instances with the
best source action for each target action. What it explains is how much
lower that is than the error of predicting nothing (`SearchResult.null_error`);
alternatives that explain at least `1 - keep_within` of what the best one
explains are kept together, each with its own action table, as the paper's
Table 1 keeps two (in `mc3d` the alternative for the car's x and the one for
its y each explain about as much; one variable alone explains far less).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from pipeline.agents.fitted_rmax.config import FittedRMaxConfig
from pipeline.tasks.spec import TaskSpec
from pipeline.transfer.mapping import format_mapping
from pipeline.transfer.source import SourceInstances

MAX_ALTERNATIVES = 5000
"""Refuse a search over more candidate alternatives than this (the tasks have too many alike variables)."""


@dataclass(frozen=True)
class SearchConfig:
    """How candidates are scored; the averager's settings are Fitted R-MAX's (the paper's by default)."""

    breadth: float = 0.4
    """b of the averager's weight `exp(-(d / b)^2)`, in scaled units (FittedRMaxConfig.breadth)."""
    min_fraction: float = 0.1
    """An instance adding less than this share of the running weight ends a list."""
    min_weight: float = 0.0
    """Instances weighing less never count."""
    threshold: float = 1.0
    """Neighbours weighing less in all are no prediction (the exploration threshold)."""
    k: int = 20
    """At most this many source instances predict one target instance."""
    keep_within: float = 0.25
    """Alternatives explaining at least `1 - keep_within` of what the best explains are written together."""

    def __post_init__(self) -> None:
        checks = [
            (self.breadth > 0 and np.isfinite(self.breadth * self.breadth), "breadth must be positive"),
            (0 < self.min_fraction <= 1, "min_fraction must be in (0, 1]"),
            (0 <= self.min_weight < 1, "min_weight must be in [0, 1)"),
            (self.threshold > 0, "threshold must be positive"),
            (self.k >= 1, "k must be at least 1"),
            (0 <= self.keep_within <= 1, "keep_within must be in [0, 1]"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"mapping search: {message}")

    @classmethod
    def of_learner(cls, rmax: FittedRMaxConfig, keep_within: float = 0.25) -> SearchConfig:
        """The averager's settings of a Fitted R-MAX config (the target learner's)."""
        return cls(
            breadth=rmax.breadth,
            min_fraction=rmax.min_fraction,
            min_weight=rmax.min_weight,
            threshold=rmax.threshold,
            k=rmax.max_source_instances,
            keep_within=keep_within,
        )


@dataclass(frozen=True)
class ActionScore:
    """One source action standing for one target action in one alternative."""

    source_action: str
    error: float
    """Mean error over the target instances of the target action."""
    spread: float
    """Standard deviation of the per-instance error."""
    unpredicted: float
    """Share of those target instances the source could not predict."""
    instances: int
    """Target instances of the target action."""


@dataclass(frozen=True)
class AlternativeScore:
    """One candidate alternative of χ_S with its best action table."""

    pairs: tuple[tuple[str, str], ...]
    """(target variable, source variable) pairs; unmapped target variables are held."""
    actions: tuple[tuple[str, str], ...]
    """(target action, best source action), in target action order."""
    error: float
    """Mean error over every target instance, each with its target action's best source action."""
    spread: float
    """Standard deviation of the per-instance error."""
    unpredicted: float
    """Share of target instances the source could not predict."""
    per_action: tuple[tuple[ActionScore, ...], ...]
    """For each target action, every source action's score, best first."""

    @property
    def label(self) -> str:
        """E.g. `y->x, y_dot->x_dot`."""
        return ", ".join(f"{t}->{s}" for t, s in self.pairs)

    def action_margin(self) -> float:
        """How much the mean error grows when one target action takes its second-best source action
        instead of its best (the smallest such growth over the target actions)."""
        n = sum(scores[0].instances for scores in self.per_action)
        growth = [
            (scores[1].error - scores[0].error) * scores[0].instances / n
            for scores in self.per_action
            if len(scores) > 1 and scores[0].instances
        ]
        return min(growth, default=float("inf"))


@dataclass(frozen=True)
class SearchResult:
    """Every candidate alternative, best first, and the ones kept for the mapping file."""

    source: TaskSpec
    target: TaskSpec
    ranked: tuple[AlternativeScore, ...]
    kept: tuple[AlternativeScore, ...]
    scored: int
    """Candidates scored: alternatives x target actions x source actions."""
    target_instances: int
    source_instances: int
    null_error: float
    """The error of predicting that nothing changes (every candidate's worst case)."""

    def explained(self, alt: AlternativeScore) -> float:
        """The share of the null error that an alternative's predictions remove."""
        return 1.0 - alt.error / self.null_error if self.null_error > 0 else 0.0

    @property
    def runner_up(self) -> AlternativeScore | None:
        """The best alternative not kept."""
        return next((alt for alt in self.ranked if alt not in self.kept), None)

    def margin(self) -> float:
        """How much worse the best wrong candidate scores than the best, as a share of the null error:
        the best alternative not kept, or the best one with one action mapped to its second choice."""
        best, runner_up = self.ranked[0], self.runner_up
        gap = runner_up.error - best.error if runner_up is not None else float("inf")
        worst_case = min(gap, best.action_margin())
        return worst_case / self.null_error if self.null_error > 0 else 0.0

    def mapping_file(self, comment: str = "") -> str:
        """The kept alternatives, each with its action table, as a mapping file (the built-in format)."""
        kept = tuple((alt.pairs, alt.actions) for alt in self.kept)
        return format_mapping(self.source, self.target, kept, comment)

    def to_dict(self, seconds: float) -> dict[str, Any]:
        """The whole result as JSON-safe data (`mapping search --json`, `learn --mapping auto`'s table)."""
        return {
            "source_task": self.source.id,
            "target_task": self.target.id,
            "scored": self.scored,
            "source_instances": self.source_instances,
            "target_instances": self.target_instances,
            "null_error": self.null_error,
            "seconds": seconds,
            "kept": [alt.label for alt in self.kept],
            "ranked": [
                {
                    "alternative": dict(alt.pairs),
                    "actions": dict(alt.actions),
                    "error": alt.error,
                    "spread": alt.spread,
                    "unpredicted": alt.unpredicted,
                    "explained": self.explained(alt),
                    "per_action": {
                        t_name: [
                            {"source_action": s.source_action, "error": s.error, "unpredicted": s.unpredicted}
                            for s in scores
                        ]
                        for t_name, scores in zip(self.target.action_names, alt.per_action, strict=True)
                    },
                }
                for alt in self.ranked
            ],
        }


def candidate_alternatives(source: TaskSpec, target: TaskSpec) -> list[tuple[tuple[str, str], ...]]:
    """Every alternative of χ_S: each target variable from a source variable of the same range, or none;
    each source variable used at most once; at least one variable mapped."""
    options: list[list[str | None]] = []
    for t in target.variables:
        same = [s.name for s in source.variables if (s.low, s.high) == (t.low, t.high)]
        options.append([None, *same])
    count = int(np.prod([len(o) for o in options], dtype=np.float64))
    if count > MAX_ALTERNATIVES * 10:
        raise ValueError(
            f"mapping search: {count:,} candidate alternatives from {source.id} to {target.id}; "
            "too many to score (write the mapping by hand, or search a task pair with fewer alike variables)"
        )
    found = []
    for choice in itertools.product(*options):
        used = [c for c in choice if c is not None]
        if used and len(used) == len(set(used)):
            found.append(tuple((t.name, c) for t, c in zip(target.variables, choice, strict=True) if c))
    if len(found) > MAX_ALTERNATIVES:
        raise ValueError(
            f"mapping search: {len(found):,} candidate alternatives from {source.id} to {target.id} "
            f"(at most {MAX_ALTERNATIVES:,}); write the mapping by hand"
        )
    return found


class _Target:
    """The target's own instances in the units errors are measured in."""

    def __init__(self, data: SourceInstances) -> None:
        task = data.task
        span = task.high - task.low
        self.task = task
        self.state = np.asarray(data.state, dtype=np.float64)
        self.action = np.asarray(data.action)
        change = (np.asarray(data.next_state, dtype=np.float64) - self.state) / span
        self.unit = np.sqrt(np.mean(change**2, axis=0))
        self.unit[self.unit == 0] = 1.0  # a variable that never changes: its range
        self.change = change / self.unit
        reward = np.asarray(data.reward, dtype=np.float64)
        self.reward_unit = float(np.sqrt(np.mean(reward**2))) or 1.0
        self.reward = reward / self.reward_unit
        self.terminated = np.asarray(data.terminated, dtype=np.float64)
        self.null = np.abs(self.change).sum(axis=1) + np.abs(self.reward) + self.terminated
        """Each instance's error when nothing is predicted to change."""


class _Source:
    """Source instances of one action, with a tree per set of mapped source columns."""

    def __init__(self, data: SourceInstances, action: int) -> None:
        task = data.task
        rows = np.flatnonzero(np.asarray(data.action) == action)
        self.span = task.high - task.low
        self.low = task.low
        self.state = np.asarray(data.state, dtype=np.float64)[rows]
        self.change = (np.asarray(data.next_state, dtype=np.float64)[rows] - self.state) / self.span
        self.reward = np.asarray(data.reward, dtype=np.float64)[rows]
        self.terminated = np.asarray(data.terminated, dtype=np.float64)[rows]
        self._trees: dict[tuple[int, ...], cKDTree] = {}

    @property
    def n(self) -> int:
        return len(self.reward)

    def tree(self, columns: tuple[int, ...]) -> cKDTree:
        if columns not in self._trees:
            cols = list(columns)
            self._trees[columns] = cKDTree((self.state[:, cols] - self.low[cols]) / self.span[cols])
        return self._trees[columns]


def _weights(dist: np.ndarray, cfg: SearchConfig) -> np.ndarray:
    """(m, k) distances, nearest first -> the averager's weights, 0 past each list's cutoff."""
    w = np.exp(-((dist / cfg.breadth) ** 2))
    w[~np.isfinite(dist)] = 0.0
    w[w < cfg.min_weight] = 0.0
    running = np.cumsum(w, axis=1) - w  # the sum before each instance
    stop = (running > 0) & (w < cfg.min_fraction * running)
    ended = np.cumsum(stop, axis=1) > 0  # the first instance adding too little ends the list
    w[ended] = 0.0
    return w


def _errors(
    target: _Target, rows: np.ndarray, source: _Source, pairs: tuple[tuple[int, int], ...], cfg: SearchConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Per target instance of `rows`: the prediction error, and whether it could be predicted at all."""
    if source.n == 0 or len(rows) == 0:
        return target.null[rows], np.zeros(len(rows), dtype=bool)
    t_cols = [t for t, _ in pairs]
    s_cols = tuple(s for _, s in pairs)
    k = min(cfg.k, source.n)
    query = (target.state[rows][:, t_cols] - source.low[list(s_cols)]) / source.span[list(s_cols)]
    dist, pos = source.tree(s_cols).query(query, k=k)
    if k == 1:
        dist, pos = dist[:, None], pos[:, None]
    w = _weights(dist, cfg)
    total = w.sum(axis=1)
    known = total >= cfg.threshold
    share = w / np.where(total > 0, total, 1.0)[:, None]
    predicted = np.zeros((len(rows), target.task.n_dims))
    moved = np.einsum("mk,mkd->md", share, source.change[pos][:, :, list(s_cols)])
    predicted[:, t_cols] = moved / target.unit[t_cols]
    reward = (share * source.reward[pos]).sum(axis=1) / target.reward_unit
    terminated = (share * source.terminated[pos]).sum(axis=1)
    err = (
        np.abs(predicted - target.change[rows]).sum(axis=1)
        + np.abs(reward - target.reward[rows])
        + np.abs(terminated - target.terminated[rows])
    )
    return np.where(known, err, target.null[rows]), known


def _stats(err: np.ndarray, known: np.ndarray) -> tuple[float, float, float]:
    if len(err) == 0:
        return 0.0, 0.0, 0.0
    return float(err.mean()), float(err.std()), float(1.0 - known.mean())


def _score_alternative(
    target: _Target,
    sources: list[_Source],
    pairs: tuple[tuple[str, str], ...],
    source_task: TaskSpec,
    cfg: SearchConfig,
) -> AlternativeScore:
    cols = tuple((target.task.index(t), source_task.index(s)) for t, s in pairs)
    all_err = np.empty(len(target.action))
    all_known = np.empty(len(target.action), dtype=bool)
    actions, per_action = [], []
    for a_t, t_name in enumerate(target.task.action_names):
        rows = np.flatnonzero(target.action == a_t)
        scores = []
        for a_s, s_name in enumerate(source_task.action_names):
            err, known = _errors(target, rows, sources[a_s], cols, cfg)
            scores.append((_stats(err, known), a_s, s_name, err, known))
        scores.sort(key=lambda s: (s[0][0], s[1]))  # lowest error, ties to the lower source action
        (_, _, best_name, best_err, best_known) = scores[0]
        all_err[rows], all_known[rows] = best_err, best_known
        actions.append((t_name, best_name))
        per_action.append(tuple(ActionScore(name, *stats, len(rows)) for stats, _, name, _, _ in scores))
    error, spread, unpredicted = _stats(all_err, all_known)
    return AlternativeScore(pairs, tuple(actions), error, spread, unpredicted, tuple(per_action))


def search_mappings(
    source: SourceInstances, target: SourceInstances, config: SearchConfig | None = None
) -> SearchResult:
    """Score every candidate alternative of χ_S (each with its best χ_A) on the target's own instances."""
    cfg = config or SearchConfig()
    if target.n == 0:
        raise ValueError(f"{target.origin} holds no target instance; run the target for an episode first")
    if source.n == 0:
        raise ValueError(f"{source.origin} holds no source instance; record a source run first")
    candidates = candidate_alternatives(source.task, target.task)
    if not candidates:
        raise ValueError(
            f"mapping search: no variable of target task {target.task.id} has the range of a variable of "
            f"source task {source.task.id}; mapped variables must share a range"
        )
    tgt = _Target(target)
    sources = [_Source(source, a) for a in range(source.task.n_actions)]
    ranked = sorted(
        (_score_alternative(tgt, sources, pairs, source.task, cfg) for pairs in candidates),
        key=lambda alt: (alt.error, -len(alt.pairs), alt.label),
    )
    null = float(tgt.null.mean())
    best_gain = null - ranked[0].error
    kept = tuple(
        alt
        for alt in ranked
        if alt is ranked[0]
        or (null - alt.error > 0 and null - alt.error >= (1 - cfg.keep_within) * best_gain)
    )
    return SearchResult(
        source=source.task,
        target=target.task,
        ranked=tuple(ranked),
        kept=kept,
        scored=len(candidates) * target.task.n_actions * source.task.n_actions,
        target_instances=target.n,
        source_instances=source.n,
        null_error=null,
    )


def joint_search(source: SourceInstances, target: SourceInstances, cfg: SearchConfig) -> tuple[float, int]:
    """The search the decomposition avoids, as a baseline (`timbrel bench mapping`): every alternative with
    every whole action table scored on every target instance; the best mean error, and how many."""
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
