"""The paper's experiments (its Section 6) as data: conditions, defaults and claims.

Defaults are the paper's: 12 trials per condition, 1000 target episodes,
sources of 100 episodes (5, 10, 20 for Figure 5a). Figure 3 runs Sarsa for
20,000 episodes, long enough to pass the ~10,000 the paper needed to find the
goal. Every claim names the metric in `pipeline.analysis.report.METRICS`
that measures it on our results; nothing here is a result. Their transfer
conditions run the paper's TIMBREL (`transfer_guard=none`); `guard` (not a
figure) tests the negative-transfer guard against it (docs/guard.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from pipeline.experiments.trials import Condition, SourceRecipe


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, and how to measure it on our results."""

    text: str
    """The claim, in the paper's words (Section 6; docs/reproduction.md lists them)."""
    metric: str
    """Key of the function in `report.METRICS` that measures it."""
    labels: tuple[str, ...]
    """Condition labels the metric looks at (first: the one the claim is about)."""
    paper: float
    """The paper's figure for it (episodes, a fraction of trials or points, a ratio) as the metric uses it."""
    shown: str = ""
    """How the report's "paper" column writes it (default: the number)."""

    @property
    def paper_text(self) -> str:
        return self.shown or f"{self.paper:g}"


@dataclass(frozen=True)
class Experiment:
    """One figure: its conditions, the condition t-tests compare against, and the paper's claims."""

    name: str
    """Name on the command line, e.g. `fig4a`."""
    title: str
    """Title of the plot and the report."""
    conditions: tuple[Condition, ...]
    """The curves of the figure."""
    baseline: str
    """Label of the condition every other one is t-tested against."""
    trials: int = 12
    """Independent trials per condition (the paper: 12)."""
    log_x: bool = False
    """Log-scale episode axis (Figure 3)."""
    window: int = 10
    """Episodes per plotted (and t-tested) point: the paper's 10-episode smoothing."""
    claims: tuple[Claim, ...] = ()
    """What the paper reports for this figure."""
    hidden: bool = False
    """Left out of `all` (machinery checks, and what is not a paper figure)."""
    analysis: str = "figure"
    """How its results are analysed: a key of `pipeline.analysis.ANALYSES` (a figure's report, or the
    sensitivity map)."""
    command: str = ""
    """The command line that runs it, as its report and plot name it; empty: `timbrel experiment NAME`."""

    @property
    def command_line(self) -> str:
        return self.command or f"timbrel experiment {self.name}"


NO_TRANSFER = "No transfer"


def _rmax(label: str, source: SourceRecipe | None = None, guard: str = "none") -> Condition:
    """mc3d, the paper's Fitted R-MAX; with a source, TIMBREL with `guard` (the figures: `none`, the
    paper's, which keeps their trials' fingerprints as they were before the guard existed)."""
    options = {"transfer_guard": guard} if source is not None else {}
    return Condition(
        label=label, task="mc3d", agent="fitted-rmax", episodes=1000, source=source, options=options
    )


def _timbrel(task: str, episodes: int, guard: str = "none") -> Condition:
    recipe = SourceRecipe(task, "fitted-rmax", episodes)
    label = f"TIMBREL from {episodes} {task} episodes" + (", guard" if guard != "none" else "")
    return _rmax(label, recipe, guard)


FIG3 = Experiment(
    name="fig3",
    title="Figure 3: Fitted R-MAX vs Sarsa(lambda)/CMAC on mc3d",
    conditions=(
        _rmax("Fitted R-MAX"),
        Condition(label="Sarsa", task="mc3d", agent="sarsa", episodes=20_000),
    ),
    baseline="Sarsa",
    log_x=True,
    claims=(
        Claim(
            "Fitted R-MAX finds the goal in about 50 episodes",
            "first_goal",
            ("Fitted R-MAX",),
            50,
            "episode ~50",
        ),
        Claim(
            "Sarsa needs about 10,000 episodes to find the goal",
            "first_goal",
            ("Sarsa",),
            10_000,
            "episode ~10,000",
        ),
    ),
)

_T100 = _timbrel("mc2d-standard", 100)
FIG4A = Experiment(
    name="fig4a",
    title="Figure 4a: TIMBREL from 100 mc2d-standard episodes vs no transfer, mc3d",
    conditions=(_rmax(NO_TRANSFER), _T100),
    baseline=NO_TRANSFER,
    claims=(
        Claim(
            "Transfer is better at every plotted point but one (episode 9)",
            "better_points",
            (_T100.label, NO_TRANSFER),
            99 / 100,
            "99/100 points",
        ),
        Claim(
            "Transfer takes fewer steps per episode over episodes 1-20 (the issue's test of Figure 4a)",
            "early_mean",
            (_T100.label, NO_TRANSFER),
            20,
            "lower, p < 0.05",
        ),
        Claim("No transfer: 10 of 12 trials find the goal", "success", (NO_TRANSFER,), 10 / 12, "10/12"),
        Claim("Transfer: 12 of 12 trials find the goal", "success", (_T100.label,), 12 / 12, "12/12"),
        Claim(
            "Transfer takes about twice the wall clock", "wall_ratio", (_T100.label, NO_TRANSFER), 2.0, "~2x"
        ),
    ),
)

_SOURCES_5A = tuple(_timbrel("mc2d-standard", n) for n in (5, 10, 20, 100))
FIG5A = Experiment(
    name="fig5a",
    title="Figure 5a: sources of 5, 10, 20 and 100 mc2d-standard episodes, mc3d",
    conditions=(_rmax(NO_TRANSFER), *_SOURCES_5A),
    baseline=NO_TRANSFER,
    claims=(
        Claim(
            "20 source episodes are about as good as 100",
            "similar",
            (_SOURCES_5A[2].label, _T100.label),
            0.8,
            "similar",
        ),
        Claim(
            "20 source episodes beat no transfer at 98 of 100 points",
            "better_points",
            (_SOURCES_5A[2].label, NO_TRANSFER),
            98 / 100,
            "98/100 points",
        ),
        Claim(
            "5 source episodes help early",
            "early_better",
            (_SOURCES_5A[0].label, NO_TRANSFER),
            3 / 5,
            "early",
        ),
        Claim(
            "10 source episodes help early",
            "early_better",
            (_SOURCES_5A[1].label, NO_TRANSFER),
            3 / 5,
            "early",
        ),
    ),
)

_NOGOAL, _HIGHPOWER = _timbrel("mc2d-nogoal", 100), _timbrel("mc2d-highpower", 100)
FIG5B = Experiment(
    name="fig5b",
    title="Figure 5b: sources mc2d-nogoal and mc2d-highpower (100 episodes), mc3d",
    conditions=(_rmax(NO_TRANSFER), _NOGOAL, _HIGHPOWER),
    baseline=NO_TRANSFER,
    claims=(
        Claim(
            "The no-goal source helps early only (4 of the first 5 points)",
            "early_only",
            (_NOGOAL.label, NO_TRANSFER),
            4 / 5,
            "4 of the first 5 points",
        ),
        Claim(
            "The high-power source helps early only",
            "early_only",
            (_HIGHPOWER.label, NO_TRANSFER),
            3 / 5,
            "early only",
        ),
        Claim("No-goal source: 9 of 12 trials find the goal", "success", (_NOGOAL.label,), 9 / 12, "9/12"),
        Claim(
            "High-power source: 9 of 12 trials find the goal", "success", (_HIGHPOWER.label,), 9 / 12, "9/12"
        ),
    ),
)

_GUARDED = tuple(_timbrel(task, 100, "on") for task in ("mc2d-nogoal", "mc2d-highpower", "mc2d-standard"))
GUARD = Experiment(
    name="guard",
    title="The negative-transfer guard: sources of 100 mc2d-nogoal, -highpower, -standard episodes, mc3d",
    conditions=(_rmax(NO_TRANSFER), *_GUARDED, _T100, _NOGOAL, _HIGHPOWER),
    baseline=NO_TRANSFER,
    claims=(
        Claim(
            "(issue #21, run with --episodes 200) No-goal source, guard: >= 11 of 12 trials reach the goal",
            "reach_goal",
            (_GUARDED[0].label,),
            11 / 12,
            ">= 11/12",
        ),
        Claim(
            "No-goal source, guard: mean steps within 10% of no transfer",
            "mean_within",
            (_GUARDED[0].label, NO_TRANSFER),
            0.10,
            "<= 1.10x",
        ),
        Claim(
            "High-power source, guard: not worse than no transfer (one-sided Welch p >= 0.05)",
            "not_worse",
            (_GUARDED[1].label, NO_TRANSFER),
            0.05,
            "p >= 0.05",
        ),
        Claim(
            "Standard source, guard: episodes 1-20 at most 2% above the paper's TIMBREL",
            "early20_within",
            (_GUARDED[2].label, _T100.label),
            0.02,
            "<= 1.02x",
        ),
    ),
    hidden=True,
)
"""The negative-transfer guard's test (not a paper figure): `timbrel experiment guard --episodes 200`."""

_RELEVANT = tuple(
    replace(_timbrel(task, 100, "relevance"), label=f"TIMBREL from 100 {task} episodes, relevance")
    for task in ("mc2d-nogoal", "mc2d-highpower", "mc2d-standard")
)
_TWO = replace(
    _RELEVANT[2],
    label="TIMBREL from 100 mc2d-standard and 100 mc2d-nogoal episodes, relevance",
    more_sources=(SourceRecipe("mc2d-nogoal", "fitted-rmax", 100),),
)
RELEVANCE = Experiment(
    name="relevance",
    title="The relevance guard (issue #37): sources of 100 mc2d-nogoal, -highpower, -standard episodes and "
    "two at once, mc3d",
    conditions=(_rmax(NO_TRANSFER), *_RELEVANT, _TWO, _GUARDED[0], _T100, _HIGHPOWER),
    baseline=NO_TRANSFER,
    claims=(
        Claim(
            "No-goal source, relevance: not worse than no transfer (one-sided Welch p >= 0.05)",
            "not_worse",
            (_RELEVANT[0].label, NO_TRANSFER),
            0.05,
            "p >= 0.05",
        ),
        Claim(
            "No-goal source, relevance: >= 11 of 12 trials reach the goal",
            "reach_goal",
            (_RELEVANT[0].label,),
            11 / 12,
            ">= 11/12",
        ),
        Claim(
            "High-power source, relevance: not worse than the paper's TIMBREL (one-sided Welch p >= 0.05)",
            "not_worse",
            (_RELEVANT[1].label, _HIGHPOWER.label),
            0.05,
            "p >= 0.05",
        ),
        Claim(
            "Standard source, relevance: episodes 1-20 at most 2% above the paper's TIMBREL",
            "early20_within",
            (_RELEVANT[2].label, _T100.label),
            0.02,
            "<= 1.02x",
        ),
        Claim(
            "Standard and no-goal sources together: not worse than the standard source alone "
            "(one-sided Welch p >= 0.05)",
            "not_worse",
            (_TWO.label, _RELEVANT[2].label),
            0.05,
            "p >= 0.05",
        ),
    ),
    hidden=True,
)
"""The relevance guard's test (not a paper figure): `timbrel experiment relevance --episodes 200`, and
`--set preset=original` for the C++ defaults (docs/guard.md)."""

SMOKE = Experiment(
    name="smoke",
    title="Smoke test of the trial runner: bang-bang, random and Sarsa on mc2d-standard",
    conditions=(
        Condition(label="Random", task="mc2d-standard", agent="random", episodes=20),
        Condition(label="Bang-bang", task="mc2d-standard", agent="bang-bang", episodes=20),
        Condition(label="Sarsa", task="mc2d-standard", agent="sarsa", episodes=20),
    ),
    baseline="Random",
    trials=2,
    claims=(
        Claim(
            "(not a paper claim) bang-bang beats random at every point",
            "better_points",
            ("Bang-bang", "Random"),
            1.0,
        ),
    ),
    hidden=True,
)
