"""An experiment's outputs from its finished trials: t-tests, success counts, wall times, report.md.

Every number in these files is computed from the trial tables on disk; each
claim's verdict follows the rule its metric's docstring states. What is
compared is the task's measure (`measure.py`): steps per episode, fewer being
better, for the paper's Mountain Car tasks; return per episode, higher being
better, for any other; success is by the task's rule.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.stats

from pipeline.analysis import stats
from pipeline.analysis.measure import STEPS, Measure, common, read_values
from pipeline.analysis.plots import plot_curves
from pipeline.experiments.paper import Claim, Experiment
from pipeline.experiments.trials import Condition, marker_success


@dataclass(frozen=True)
class ConditionResults:
    """The finished trials of one condition."""

    condition: Condition
    """The condition."""
    values: np.ndarray
    """(trials, episodes) the measure per episode (steps, or return), NaN-padded."""
    final_successes: tuple[bool, ...]
    """Per trial: its last episode succeeded (its final policy succeeds), by the task's rule."""
    first_successes: tuple[int | None, ...]
    """Per trial: the first episode (1-based) that succeeded, None if none did."""
    wall_seconds: tuple[float, ...]
    """Per trial: wall time."""
    seeds: tuple[int, ...]
    """Per trial: seed."""
    measure: Measure = STEPS
    """What `values` holds and which way is better (`measure.py`)."""

    @property
    def n(self) -> int:
        return len(self.seeds)

    def points(self, window: int) -> np.ndarray:
        return stats.smooth(self.values, window) if self.n else np.zeros((0, 0))


def load_condition(condition: Condition, folder: Path, trials: int) -> ConditionResults:
    """Read the finished trials (those with a done marker) among the first `trials` of a condition."""
    markers = [
        (path, json.loads(path.read_text()))
        for path in (folder / f"trial-{k:02d}.json" for k in range(trials))
        if path.exists()
    ]
    measure, values = read_values(condition.task, [path.with_suffix(".parquet") for path, _ in markers])
    outcomes = [marker_success(marker) for _, marker in markers]
    return ConditionResults(
        condition,
        values,
        tuple(final for final, _ in outcomes),
        tuple(first for _, first in outcomes),
        tuple(float(marker["wall_seconds"]) for _, marker in markers),
        tuple(int(marker["seed"]) for _, marker in markers),
        measure,
    )


def measure_of_results(results: Mapping[str, ConditionResults], what: str) -> Measure:
    """The one measure of conditions compared together (those with finished trials, if any have)."""
    ran = [r.measure for r in results.values() if r.n] or [r.measure for r in results.values()]
    return common(ran, what)


# --- metrics: (claim, results, window) -> (our finding, agrees?) -------------------
Results = dict[str, ConditionResults]
Metric = Callable[[Claim, Results, int], tuple[str, bool | None]]
METRICS: dict[str, Metric] = {}
"""Each claim metric by name; its docstring says how it decides, in the paper's words (steps, goal)."""
OTHER_DOCS: dict[str, str] = {}
"""The same, for any other measure: a template of `Measure` `m`'s words (return, success)."""


def metric(name: str, other: str, alias: str = "") -> Callable[[Metric], Metric]:
    """Register a metric; `other`: its rule in the words of any measure (`{m.name}`, `{m.better}`...);
    `alias`: a name of it for claims about tasks whose success is not a goal."""

    def add(fn: Metric) -> Metric:
        for key in filter(None, (name, alias)):
            METRICS[key] = fn
            OTHER_DOCS[key] = other
        return fn

    return add


def describe(name: str, measure: Measure) -> str:
    """How metric `name` decides, in the words of `measure`."""
    return str(METRICS[name].__doc__) if measure == STEPS else OTHER_DOCS[name].format(m=measure)


def _measure(claim: Claim, results: Results) -> Measure:
    return common([results[label].measure for label in claim.labels], claim.text)


def _tests(claim: Claim, results: Results, window: int) -> stats.PointTests:
    a, b = (results[label].points(window) for label in claim.labels[:2])
    return stats.welch(a, b, lower_is_better=_measure(claim, results).lower_is_better)


def _worse(tests: stats.PointTests) -> str:
    """ "; worse at k/n points" where the first condition is significantly worse, else ""."""
    worse = tests.b_better()
    return f"; **worse** at {int(worse.sum())}/{len(worse)} points" if worse.any() else ""


@metric(
    "first_goal",
    "Median {m.first} episode over the trials that had one; agrees within a factor of 3.",
    alias="first_success",
)
def first_goal(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Median first goal episode over the trials that found it; agrees within a factor of 3."""
    r = results[claim.labels[0]]
    found = [f for f in r.first_successes if f is not None]
    if not found:
        longest = r.values.shape[1]
        verdict = None if longest < claim.paper else False
        never = "never found" if r.measure.goal else "no success"
        return f"{never} in {longest} episodes ({r.n} trials)", verdict
    median = float(np.median(found))
    agrees = claim.paper / 3 <= median <= claim.paper * 3 and 2 * len(found) >= r.n
    had = "found it" if r.measure.goal else "succeeded"
    return (
        f"median episode {median:g} ({len(found)}/{r.n} trials {had}; range {min(found)}-{max(found)})",
        agrees,
    )


@metric(
    "success",
    "Trials whose last episode {m.succeeded}; agrees within 2 trials in 12 of the paper's fraction.",
)
def success(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Trials whose last episode reached the goal; agrees within 2 trials in 12 of the paper's fraction."""
    r = results[claim.labels[0]]
    k = stats.successes(r.final_successes)
    return f"{k}/{r.n} trials", bool(abs(k / max(r.n, 1) - claim.paper) <= 2 / 12 + 1e-9)


@metric(
    "better_points",
    "Points where the first condition {m.better}; agrees if >= paper - 5%.",
)
def better_points(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Points where the first condition takes significantly fewer steps; agrees if >= paper - 5%."""
    tests = _tests(claim, results, window)
    better = tests.a_better()
    total = len(better)
    missed = [int((i + 1) * window) for i in np.flatnonzero(~better)][:8]
    note = (
        f"; not at episodes {', '.join(map(str, missed))}{'...' if (~better).sum() > 8 else ''}"
        if missed
        else ""
    )
    agrees = bool(better.sum() / max(total, 1) >= claim.paper - 0.05)
    return f"{int(better.sum())}/{total} points (p < 0.05){note}{_worse(tests)}", agrees


@metric(
    "similar",
    "Points with no significant difference; agrees if at least the paper's fraction (0.8) of them.",
)
def similar(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Points with no significant difference; agrees if at least the paper's fraction (0.8) of them."""
    tests = _tests(claim, results, window)
    same = ~tests.significant
    return f"no significant difference at {int(same.sum())}/{len(same)} points", bool(
        same.mean() >= claim.paper
    )


@metric(
    "early_better",
    "Significantly better ({m.name}) at the first 5 points; agrees if at least the paper's fraction x 5 of "
    "them are.",
)
def early_better(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Significantly better at the first 5 points; agrees if at least the paper's fraction x 5 of them are."""
    tests = _tests(claim, results, window)
    better = tests.a_better()[:5]
    return f"better at {int(better.sum())} of the first {len(better)} points{_worse(tests)}", bool(
        better.sum() >= claim.paper * 5
    )


@metric(
    "early_only",
    "Better ({m.name}) early (>= paper x 5 of the first 5 points) and at <= 10% of the points after the "
    "first 20%.",
)
def early_only(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Better early (>= paper x 5 of the first 5 points) and at <= 10% of the points after the first 20%."""
    tests = _tests(claim, results, window)
    better = tests.a_better()
    late = better[max(5, len(better) // 5) :]
    early_ok = better[:5].sum() >= claim.paper * 5
    late_share = late.mean() if len(late) else 0.0
    text = (
        f"better at {int(better[:5].sum())} of the first 5 points, {int(late.sum())}/{len(late)} later points"
        f"{_worse(tests)}"
    )
    return text, bool(early_ok and late_share <= 0.1)


def _per_trial_means(claim: Claim, results: Results, n: int | None) -> tuple[np.ndarray, np.ndarray]:
    a, b = (np.nanmean(results[label].values[:, :n], axis=1) for label in claim.labels[:2])
    return a, b


@metric(
    "early_mean",
    "Per-trial mean {m.name} over the first `paper` episodes, Welch t-test; agrees if better with p < 0.05.",
)
def early_mean(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Per-trial mean steps over the first `paper` episodes, Welch t-test; agrees if lower with p < 0.05."""
    m = _measure(claim, results)
    a, b = _per_trial_means(claim, results, int(claim.paper))
    if len(a) < 2 or len(b) < 2:
        return f"needs 2 trials of each ({len(a)} and {len(b)})", None
    test = scipy.stats.ttest_ind(a, b, equal_var=False)
    text = f"{a.mean():.1f} vs {b.mean():.1f} {m.per_episode} (Welch p = {test.pvalue:.3g})"
    return text, bool(m.better_than(a.mean(), b.mean()) and test.pvalue < 0.05)


@metric(
    "reach_goal",
    "Trials that succeed at least once; agrees if at least the paper's (the issue's) fraction.",
    alias="ever_succeeds",
)
def reach_goal(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Trials that reach the goal at least once; agrees if at least the paper's (the issue's) fraction."""
    r = results[claim.labels[0]]
    found = sum(f is not None for f in r.first_successes)
    return f"{found}/{r.n} trials", bool(r.n and found / r.n >= claim.paper - 1e-9)


def _within(claim: Claim, results: Results, n: int | None) -> tuple[str, bool | None]:
    m = _measure(claim, results)
    a, b = _per_trial_means(claim, results, n)
    if len(a) < 2 or len(b) < 2:
        return f"needs 2 trials of each ({len(a)} and {len(b)})", None
    if not m.lower_is_better:  # a return may be negative or 0: worse by at most `paper` of its size
        gap = a.mean() - b.mean()
        text = f"{a.mean():.1f} vs {b.mean():.1f} {m.per_episode} ({gap:+.1f})"
        return text, bool(gap >= -claim.paper * abs(b.mean()))
    ratio = a.mean() / b.mean()
    return f"{a.mean():.1f} vs {b.mean():.1f} {m.per_episode} ({ratio:.3f}x)", bool(ratio <= 1 + claim.paper)


@metric(
    "mean_within",
    "Mean {m.per_episode} over all episodes; agrees if worse than the second condition's by at most paper x "
    "its size.",
)
def mean_within(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Mean steps per episode over all episodes; agrees if at most (1 + paper) x the second condition's."""
    return _within(claim, results, None)


@metric(
    "early20_within",
    "Mean {m.per_episode} over episodes 1-20; agrees if worse than the second condition's by at most paper x "
    "its size.",
)
def early20_within(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Mean steps per episode over episodes 1-20; agrees if at most (1 + paper) x the second condition's."""
    return _within(claim, results, 20)


@metric(
    "not_worse",
    'Mean {m.name} over all episodes, one-sided Welch test of "{m.worse}"; agrees if p >= the paper\'s.',
)
def not_worse(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Mean steps over all episodes, one-sided Welch test of "more steps"; agrees if p >= the paper's."""
    m = _measure(claim, results)
    a, b = _per_trial_means(claim, results, None)
    if len(a) < 2 or len(b) < 2:
        return f"needs 2 trials of each ({len(a)} and {len(b)})", None
    p = float(scipy.stats.ttest_ind(a, b, equal_var=False, alternative=m.worse_alternative).pvalue)
    return f"{a.mean():.1f} vs {b.mean():.1f} {m.per_episode} (one-sided p = {p:.3g})", bool(p >= claim.paper)


@metric(
    "wall_ratio",
    "Mean wall time per trial, first condition over second; agrees within [0.7, 1.5] x the paper's.",
)
def wall_ratio(claim: Claim, results: Results, window: int) -> tuple[str, bool | None]:
    """Mean wall time per trial, first condition over second; agrees within [0.7, 1.5] x the paper's."""
    a, b = (float(np.mean(results[label].wall_seconds)) for label in claim.labels[:2])
    ratio = a / b if b else float("nan")
    agrees = bool(claim.paper * 0.7 <= ratio <= claim.paper * 1.5)
    return f"{ratio:.2f}x ({a:.0f} s vs {b:.0f} s per trial)", agrees


# --- files ---------------------------------------------------------------------
def _write_csv(path: Path, header: list[str], rows: list[list[object]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def write_ttests(exp: Experiment, results: Results, path: Path) -> None:
    """Per-point Welch t-tests of every condition against the baseline; `better` by the task's measure."""
    lower = measure_of_results(results, exp.name).lower_is_better
    base = results[exp.baseline].points(exp.window)
    rows: list[list[object]] = []
    for label, r in results.items():
        if label == exp.baseline or not r.n or not base.size:
            continue
        a = r.points(exp.window)
        tests = stats.welch(a, base, lower_is_better=lower)
        mean_a, mean_b = stats.mean_sem(a)[0], stats.mean_sem(base)[0]
        episodes = stats.block_episodes(
            min(r.values.shape[1], results[exp.baseline].values.shape[1]), exp.window
        )
        for i in range(len(tests.p)):
            rows.append([
                label, exp.baseline, i + 1, int(episodes[i]), f"{mean_a[i]:.2f}", f"{mean_b[i]:.2f}",
                f"{tests.t[i]:.4g}", f"{tests.p[i]:.4g}", bool(tests.significant[i]),
                "condition" if tests.a_better()[i] else ("baseline" if tests.b_better()[i] else ""),
            ])  # fmt: skip
    header = [
        "condition",
        "versus",
        "point",
        "episode",
        "mean",
        "mean_versus",
        "t",
        "p",
        "significant",
        "better",
    ]
    _write_csv(path, header, rows)


SUCCESS_HEADERS = {
    True: ["final_policy_reaches_goal", "ever_reached_goal", "median_first_goal_episode"],
    False: ["final_policy_succeeds", "ever_succeeded", "median_first_success_episode"],
}
"""`success.csv`'s columns where success is the goal (the paper's tasks), and by any other task's rule."""


def write_success(results: Results, path: Path) -> None:
    """Per condition: trials whose final policy succeeds, that ever succeeded, the median first success."""
    rows: list[list[object]] = []
    for label, r in results.items():
        found = [f for f in r.first_successes if f is not None]
        median = f"{np.median(found):g}" if found else ""
        rows.append([label, r.n, stats.successes(r.final_successes), len(found), median])
    header = ["condition", "trials", *SUCCESS_HEADERS[measure_of_results(results, str(path.parent)).goal]]
    _write_csv(path, header, rows)


def write_wall_times(results: Results, path: Path) -> None:
    rows: list[list[object]] = [
        [label, seed, int(np.sum(~np.isnan(r.values[i]))), f"{wall:.2f}"]
        for label, r in results.items()
        for i, (seed, wall) in enumerate(zip(r.seeds, r.wall_seconds, strict=True))
    ]
    _write_csv(path, ["condition", "seed", "episodes", "wall_seconds"], rows)


def _summary_rows(exp: Experiment, results: Results) -> list[str]:
    m = measure_of_results(results, exp.name)
    final = "final policy reaches goal" if m.goal else "final policy succeeds"
    lines = [
        f"| condition | agent | task | source | trials | episodes | mean {m.name}, first 10 "
        f"| mean {m.name}, last 10 | {final} | wall s / trial |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in results.items():
        c = r.condition
        source = (
            f"{c.source.episodes} {c.source.task} episodes" if c.source else (str(c.source_dataset or "none"))
        )
        if not r.n:
            lines.append(f"| {label} | {c.agent} | {c.task} | {source} | 0 | - | - | - | - | - |")
            continue
        first, last = np.nanmean(r.values[:, :10]), np.nanmean(r.values[:, -10:])
        lines.append(
            f"| {label} | {c.agent} | {c.task} | {source} | {r.n} | {r.values.shape[1]} | {first:.1f} | "
            f"{last:.1f} | {stats.successes(r.final_successes)}/{r.n} | {np.mean(r.wall_seconds):.1f} |"
        )
    return lines


def _claim_rows(exp: Experiment, results: Results) -> list[str]:
    lines = ["| the paper's claim | paper | ours | agrees |", "|---|---|---|---|"]
    differ: list[str] = []
    for claim in exp.claims:
        if any(not results[label].n for label in claim.labels):
            ours, agrees = "not measured (a condition has no finished trials)", None
        else:
            ours, measured = METRICS[claim.metric](claim, results, exp.window)
            agrees = None if measured is None else bool(measured)  # numpy bools are not `False`
        verdict = {True: "yes", False: "**no**", None: "cannot tell"}[agrees]
        lines.append(f"| {claim.text} | {claim.paper_text} | {ours} | {verdict} |")
        if agrees is False:
            differ.append(f"- {claim.text}: the paper {claim.paper_text}, ours {ours}.")
    if exp.claims:
        lines += [
            "",
            "Where we differ from the paper:" if differ else "No measured claim differs from the paper.",
        ]
        lines += differ
    return lines


def settings(exp: Experiment, conditions: tuple[Condition, ...]) -> str:
    """The `--set` options every Fitted R-MAX condition shares beyond the experiment's own, as
    ` --set NAME=VALUE ...` (empty for the paper's runs): what tells a figure at another preset apart."""
    own = {c.label: c.options for c in exp.conditions}
    added = [
        {k: v for k, v in c.options.items() if own.get(c.label, {}).get(k, object()) != v}
        for c in conditions
        if c.agent == "fitted-rmax"
    ]
    common = (
        {k: v for k, v in added[0].items() if all(a.get(k, object()) == v for a in added)} if added else {}
    )
    return "".join(f" --set {k}={v}" for k, v in sorted(common.items()))


def write_report(exp: Experiment, results: Results, folder: Path, png: Path, extra: str = "") -> Path:
    """report.md: the conditions, our numbers next to the paper's claim by claim, and the figure.

    `extra`: the shared `--set` options (`settings`), named in the command that generated it."""
    m = measure_of_results(results, exp.name)
    lines = [
        f"# {exp.title}",
        "",
        f"Generated by `{exp.command_line}{extra}` from the trial tables in this folder. "
        f"Points are means of {exp.window}-episode blocks; t-tests are Welch's (p < 0.05) per point against "
        f"**{exp.baseline}** (`ttests.csv`). {_success_sentence(m)}",
        "",
        "## Conditions",
        "",
        *_summary_rows(exp, results),
        "",
        "## Claim by claim",
        "",
        *_claim_rows(exp, results),
        "",
        "How each verdict is decided:",
        "",
        *(f"- `{c.metric}`: {describe(c.metric, m)}" for c in _unique_metrics(exp)),
        "",
        f"![{exp.title}]({png.name})",
        "",
    ]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


def _success_sentence(m: Measure) -> str:
    """What the report compares and what success is, in the task's terms."""
    if m == STEPS:
        return "A trial succeeds when its last episode reaches the goal."
    better = "fewer is better" if m.lower_is_better else "higher is better"
    return (
        f"Each episode is measured by its {m.name} ({better}); an episode succeeds when {m.rule}, and a "
        "trial succeeds when its last episode does."
    )


def _unique_metrics(exp: Experiment) -> list[Claim]:
    seen: dict[str, Claim] = {}
    for c in exp.claims:
        seen.setdefault(c.metric, c)
    return list(seen.values())


def analyse(exp: Experiment, folder: Path, conditions: tuple[Condition, ...], trials: int) -> Path:
    """Write curves.png, ttests.csv, success.csv, wall_time.csv and report.md; returns report.md."""
    results = {c.label: load_condition(c, folder / c.slug, trials) for c in conditions}
    extra = settings(exp, conditions)
    png = plot_curves(
        {label: r.values for label, r in results.items()},
        folder / "curves.png",
        exp.title + (f"\n({exp.command_line}{extra})" if extra or exp.command else ""),
        exp.window,
        exp.log_x,
        measure_of_results(results, exp.name),
    )
    write_ttests(exp, results, folder / "ttests.csv")
    write_success(results, folder / "success.csv")
    write_wall_times(results, folder / "wall_time.csv")
    return write_report(exp, results, folder, png, extra)
