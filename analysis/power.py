"""Power: the probability that each hypothesis H1-H5 is supported at N participants, from a study's data.

Two estimates side by side, for every N of the grid:

- **resampling**: draw N participants with replacement (balanced over the design's sequences,
  ``analysis.resampling``), apply the report's verdict to each resample, and count the share of resamples in
  which the hypothesis is supported, with its 95 % Wilson interval. The verdict is the report's
  (``analysis.hypotheses``: the same claims, the same omnibus gate, post-hoc test, non-inferiority test and
  decision rule ``better_holds``), computed for all resamples at once by ``analysis.vectorised``;
  ``report_claims`` runs the report's own code on one resample, and the tests check the two agree.
- **analytic**: from the source's observed effect sizes, pingouin's ``power_rm_anova`` (generalised eta
  squared, the mean correlation between treatments, and the Greenhouse-Geisser epsilon where Mauchly's test
  rejects sphericity in the source) for the omnibus test and ``power_ttest`` (paired: Cohen's d_z on the
  claim's side at alpha / 2, two-sided; divided by the number of pairs under Holm or Bonferroni, exact for
  Bonferroni and Holm's first step) for the post-hoc test; for the non-inferiority test, ``power_ttest``
  one-sided at alpha with d = (mean(d) - margin) / sd(d). A claim or a hypothesis needs all of its tests to
  reject, so its analytic value is the smallest of its tests' powers: an upper bound on the chance that all
  reject together (labelled "analytic bound").

Every row of the result is one (hypothesis, task, measure, test, method, n) with power and (for resampling)
its interval; ``n80`` is the N at which each first reaches 80 %.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pingouin as pg
from statsmodels.stats.proportion import proportion_confint

from analysis import vectorised
from analysis.data import StudyData
from analysis.hypotheses import HYPOTHESES, ClaimSpec, HypothesisSpec, better_holds, evaluate
from analysis.options import AnalysisOptions
from analysis.resampling import SamplingPlan, plan_sampling
from analysis.results import Entry, StudyResults, analyze
from study.errors import UserError

TARGET_POWER = 0.8
MAX_N = 10_000
MIN_REPS = 100
MAX_REPS = 100_000  # a power's standard error is then 0.0016: more only takes longer (hours, with no gain)
CONFIDENCE = 0.95
RESAMPLING, ANALYTIC, ANALYTIC_BOUND = "resampling", "analytic", "analytic bound"
VERDICT = "verdict"
COLUMNS: tuple[str, ...] = ("hypothesis", "task", "measure", "test", "method", "n", "power", "ci_low", "ci_high")
# Values held in memory per chunk of resamples: (resamples x N x treatments) stays near this.
CHUNK_VALUES = 3_000_000


@dataclass(frozen=True)
class PowerSettings:
    """n_values: the N asked for (before rounding to whole blocks). reps: resamples per N. seed: the random
    seed (the same seed, source and settings give the same powers). options: the analysis's settings (alpha,
    margin, correction) used by every verdict."""

    n_values: tuple[int, ...]
    reps: int = 1000
    seed: int = 0
    options: AnalysisOptions = field(default_factory=AnalysisOptions)


@dataclass(frozen=True)
class TestLabel:
    """One row family of power.csv: the hypothesis, and for a single test or claim its task, measure and
    test name (``VERDICT`` for the hypothesis itself, with empty task and measure)."""

    hypothesis: str
    task: str
    measure: str
    test: str


@dataclass(eq=False)
class PowerStudy:
    """Everything power.csv, power.md, power.png and power.json are made of.

    data, plan, settings: what was resampled and how. n_grid: the N used (whole blocks), rounded: (asked,
    used) for every N that was rounded. table: power.csv's rows (``COLUMNS``). n80: label -> {method: the
    smallest N (resampling: of the grid; analytic: solved, in whole blocks) with power >= 80 %, or None}.
    source_results, source_verdicts: the report on the source itself. untestable: hypothesis code -> why it
    cannot be tested from this source.
    """

    data: StudyData
    plan: SamplingPlan
    settings: PowerSettings
    n_grid: tuple[int, ...]
    rounded: tuple[tuple[int, int], ...]
    table: pd.DataFrame
    n80: dict[TestLabel, dict[str, int | None]]
    source_results: StudyResults
    source_verdicts: dict[str, str]
    untestable: dict[str, str]


def parse_n_spec(spec: str) -> tuple[int, ...]:
    """``START:STOP:STEP`` (inclusive, e.g. ``6:60:6``), a comma-separated list (``6,12,24``) or one number.
    Raises ``UserError`` naming ``--n`` on anything else."""
    text = spec.strip()
    expected = "expected START:STOP:STEP (e.g. 6:60:6), a comma-separated list (6,12,24) or one whole number"
    try:
        if ":" in text:
            parts = [int(p) for p in text.split(":")]
            if len(parts) != 3 or parts[2] <= 0 or parts[1] < parts[0]:
                raise ValueError
            if parts[1] > MAX_N:  # refused here, before a range of billions is built
                raise UserError(f"--n {spec!r}: STOP {parts[1]:,} is above {MAX_N:,}; expected every N <= {MAX_N:,}")
            values = tuple(range(parts[0], parts[1] + 1, parts[2]))
        else:
            values = tuple(int(p) for p in text.split(","))
    except ValueError:
        raise UserError(f"--n {spec!r}: {expected}") from None
    if not values:
        raise UserError(f"--n {spec!r}: {expected}")
    return values


def check_settings(settings: PowerSettings, plan: SamplingPlan) -> tuple[tuple[int, ...], tuple[tuple[int, int], ...]]:
    """The grid of N in whole blocks and the (asked, used) pairs that were rounded; ``UserError`` for an N
    below one block (or 3, the fewest participants the tests need with replacement) or above ``MAX_N``, or
    fewer than ``MIN_REPS`` resamples."""
    problems = settings.options.problems()
    if problems:
        raise UserError(problems[0])
    if settings.options.anova != "rm":
        # The vectorised verdict gates on the repeated-measures ANOVA, the design's test.
        raise UserError(f"anova {settings.options.anova!r}: power judges with the repeated-measures ANOVA only")
    if settings.reps < MIN_REPS:
        raise UserError(f"--reps {settings.reps}: expected at least {MIN_REPS} resamples per N (the Monte Carlo "
                        f"error of a power from 100 resamples is already +-0.05)")
    if settings.reps > MAX_REPS:
        raise UserError(f"--reps {settings.reps}: expected at most {MAX_REPS:,} resamples per N (a power's standard "
                        f"error is then 0.0016; more only takes longer)")
    smallest = max(plan.block, 3)
    for n in settings.n_values:
        if n < smallest:
            what = f"one block of the design ({plan.block} participants)" if plan.block >= 3 else "3 participants"
            raise UserError(f"--n: N = {n} is below {what}; expected every N >= {smallest}")
        if n > MAX_N:
            raise UserError(f"--n: N = {n} is above {MAX_N:,}; expected every N <= {MAX_N:,}")
    grid = sorted({plan.round_n(n) for n in settings.n_values})
    rounded = tuple((n, plan.round_n(n)) for n in settings.n_values if plan.round_n(n) != n)
    return tuple(grid), rounded


@dataclass(frozen=True)
class EntryArrays:
    """One task x measure as arrays: values (participants x the task's treatments), complete (participants
    with every value), treatments (keys, columns of values), lower_is_better (the measure's direction, from
    the data's vocabulary)."""

    values: np.ndarray
    complete: np.ndarray
    treatments: tuple[str, ...]
    lower_is_better: bool


def entry_arrays(data: StudyData, keys: set[tuple[str, str]]) -> dict[tuple[str, str], EntryArrays]:
    """The arrays of each (task, measure) in ``keys``, with the task's treatments as ``analyze`` finds them
    (those anyone has a value for in the task) and participants in ``data.participants`` order."""
    m = data.measures
    out = {}
    for task, measure in keys:
        in_task = m[(m["task_key"] == task) & m["value"].notna()]
        present = set(in_task["treatment_key"])
        treatments = tuple(t for t in data.treatments if t in present)
        rows = m[(m["task_key"] == task) & (m["measure_key"] == measure)]
        wide = rows.pivot(index="participant", columns="treatment_key", values="value")
        wide = wide.reindex(index=data.participants, columns=list(treatments))
        values = wide.to_numpy(float)
        out[(task, measure)] = EntryArrays(values, np.isfinite(values).all(axis=1), treatments,
                                           data.vocabulary.measure(measure).lower_is_better)
    return out


def claim_outcomes(
    entries: dict[tuple[str, str], EntryArrays], claims: list[ClaimSpec], idx: np.ndarray, options: AnalysisOptions,
) -> dict[ClaimSpec, dict[str, np.ndarray]]:
    """For resamples ``idx`` (R, N: participant indices), per claim: "holds" (the report's decision) and each
    of its tests' rejections ("rm_anova" and "paired_t" for a "better" claim, "noninferiority" for the
    other), boolean arrays of shape (R,)."""
    alpha = options.alpha
    stats: dict[tuple[str, str], tuple[vectorised.RmAnova, dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]]] = {}
    out: dict[ClaimSpec, dict[str, np.ndarray]] = {}
    for claim in claims:
        entry = entries[(claim.task, claim.measure)]
        lower = entry.lower_is_better
        y, w = entry.values[idx], entry.complete[idx]
        cols = {t: i for i, t in enumerate(entry.treatments)}
        if claim.kind == "not_inferior":
            p = vectorised.noninferiority(y[..., cols[claim.a]], y[..., cols[claim.b]], w, options.margin_pct, lower)
            out[claim] = {"holds": p < alpha, "noninferiority": p < alpha}
            continue
        if (claim.task, claim.measure) not in stats:
            stats[(claim.task, claim.measure)] = (vectorised.rm_anova(y, w), _posthoc(y, w, entry.treatments, options))
        rm, pairs = stats[(claim.task, claim.measure)]
        gate = rm.gate(alpha)
        p, diff = pairs[(claim.a, claim.b)]
        side = diff < 0 if lower else diff > 0
        out[claim] = {"holds": better_holds(gate, p, diff, lower, alpha), "rm_anova": gate < alpha,
                      "paired_t": (p < alpha) & side}
    return out


def _posthoc(
    y: np.ndarray, w: np.ndarray, treatments: tuple[str, ...], options: AnalysisOptions,
) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """(p that decides, mean difference) for every ordered pair of treatments, per resample."""
    pairs = list(itertools.combinations(range(len(treatments)), 2))
    tests = [vectorised.paired_t(y[..., i], y[..., j], w) for i, j in pairs]
    p = np.stack([t.p for t in tests], axis=1)
    if options.correction != "none":
        p = vectorised.adjust(p, options.correction)
    out = {}
    for col, ((i, j), test) in enumerate(zip(pairs, tests, strict=True)):
        a, b = treatments[i], treatments[j]
        out[(a, b)] = (p[:, col], test.mean_diff)
        out[(b, a)] = (p[:, col], -test.mean_diff)
    return out


def resample_data(data: StudyData, drawn: np.ndarray) -> StudyData:
    """The study made of the participants at indices ``drawn`` (one resample), each draw a participant of its
    own (R0001, R0002, ...), so a participant drawn twice counts twice, as in the vectorised tests."""
    by_code = dict(tuple(data.measures.groupby("participant", sort=False)))
    codes = data.participants
    parts = [by_code[codes[i]].assign(participant=f"R{j + 1:04d}") for j, i in enumerate(drawn)]
    measures = pd.concat(parts, ignore_index=True)
    return dataclasses.replace(data, measures=measures, preferences=None, allocations=None)


def hypotheses_only(data: StudyData) -> StudyData:
    """``data`` with only the measures the hypotheses read. Each task x measure is analysed on its own, so the
    others cannot change a verdict; leaving them out spares their tests (the Likert items' Wilcoxon tests
    are slow on small samples)."""
    used = {c.measure for h in HYPOTHESES for c in h.claims}
    return dataclasses.replace(data, measures=data.measures[data.measures["measure_key"].isin(used)])


def report_claims(data: StudyData, drawn: np.ndarray, options: AnalysisOptions) -> list[list[bool | None]]:
    """The report's own verdict on one resample: each hypothesis's claims' ``holds`` (``analysis.hypotheses
    .evaluate`` on ``analysis.results.analyze`` of ``hypotheses_only``), in ``HYPOTHESES`` order. The slow path
    the vectorised one stands for."""
    resample = hypotheses_only(resample_data(data, drawn))
    return [[c.holds for c in h.claims] for h in evaluate(analyze(resample, options))]


def _labels(h: HypothesisSpec, claim: ClaimSpec, margin_pct: float) -> dict[str, TestLabel]:
    """The labels of a claim's rows: the claim itself and each of its tests."""
    def label(test: str) -> TestLabel:
        return TestLabel(h.code, claim.task, claim.measure, test)

    if claim.kind == "not_inferior":
        return {"holds": label(f"claim {claim.a} not inferior to {claim.b}"),
                "noninferiority": label(f"noninferiority {claim.a}-{claim.b} ({margin_pct:g} % margin)")}
    return {"holds": label(f"claim {claim.a} better than {claim.b}"), "rm_anova": label("rm_anova"),
            "paired_t": label(f"paired_t {claim.a}-{claim.b}")}


def compute_power(data: StudyData, settings: PowerSettings, protocol: Path | None = None) -> PowerStudy:
    """Resampling and analytic power of H1-H5 on ``data`` (see the module docstring). Raises ``UserError`` on
    bad settings, or when the source can test none of the hypotheses."""
    plan = plan_sampling(data, protocol)
    n_grid, rounded = check_settings(settings, plan)
    options = settings.options
    results = analyze(hypotheses_only(data), options)
    verdicts = evaluate(results)
    untestable = {}
    for spec, judged in zip(HYPOTHESES, verdicts, strict=True):
        missing = next((c.text for c in judged.claims if c.holds is None), None)
        if missing is not None:
            untestable[spec.code] = missing
    testable = [h for h in HYPOTHESES if h.code not in untestable]
    if not testable:
        first = next(iter(untestable.values()))
        raise UserError(f"{data.source}: none of H1-H5 can be tested from these data (e.g. {first}); expected the "
                        "tasks pick_and_place, deceptive_grasping, shelving under teleop, sag and vosa")
    claims = [c for h in testable for c in h.claims]
    entries = entry_arrays(data, {(c.task, c.measure) for c in claims})
    rows: list[dict[str, object]] = []
    powers: dict[TestLabel, dict[str, list[float]]] = {}

    def add(label: TestLabel, method: str, n: int, value: float, low: float = math.nan,
            high: float = math.nan) -> None:
        rows.append({"hypothesis": label.hypothesis, "task": label.task, "measure": label.measure,
                     "test": label.test, "method": method, "n": n, "power": value, "ci_low": low, "ci_high": high})
        powers.setdefault(label, {}).setdefault(method, []).append(value)

    analytic = _analytic(results, testable, n_grid, options, plan.block)
    for n in n_grid:
        counts = _resampled_counts(plan, entries, testable, claims, n, settings)
        for h in testable:
            verdict = TestLabel(h.code, "", "", VERDICT)
            add(verdict, RESAMPLING, n, *_share(counts[(h.code, None, VERDICT)], settings.reps))
            every_test = []
            for claim in h.claims:
                labels = _labels(h, claim, options.margin_pct)
                for key, label in labels.items():
                    add(label, RESAMPLING, n, *_share(counts[(h.code, claim, key)], settings.reps))
                tests = [analytic.values[(label, n)] for label in _tests(labels)]
                for label, value in zip(_tests(labels), tests, strict=True):
                    add(label, ANALYTIC, n, value)
                add(labels["holds"], ANALYTIC_BOUND, n, float(np.min(tests)))
                every_test += tests
            add(verdict, ANALYTIC_BOUND, n, float(np.min(every_test)))
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    n80 = {label: {method: _first_reaching(n_grid, values) for method, values in by_method.items()}
           for label, by_method in powers.items()}
    for h in testable:
        every_label = []
        for claim in h.claims:
            labels = _labels(h, claim, options.margin_pct)
            for label in _tests(labels):
                n80[label][ANALYTIC] = analytic.n80[label]
            n80[labels["holds"]][ANALYTIC_BOUND] = _largest([analytic.n80[lb] for lb in _tests(labels)])
            every_label += _tests(labels)
        n80[TestLabel(h.code, "", "", VERDICT)][ANALYTIC_BOUND] = _largest([analytic.n80[lb] for lb in every_label])
    return PowerStudy(data=data, plan=plan, settings=settings, n_grid=n_grid, rounded=rounded, table=table, n80=n80,
                      source_results=results, source_verdicts={h.code: h.verdict for h in verdicts},
                      untestable=untestable)


def _share(count: int, reps: int) -> tuple[float, float, float]:
    """(power, Wilson interval low, high) of ``count`` supporting resamples out of ``reps``."""
    low, high = proportion_confint(count, reps, alpha=1.0 - CONFIDENCE, method="wilson")
    return count / reps, float(low), float(high)


def _tests(labels: dict[str, TestLabel]) -> list[TestLabel]:
    """A claim's single tests' labels (every label but the claim's own)."""
    return [label for key, label in labels.items() if key != "holds"]


def _largest(values: list[int | None]) -> int | None:
    return None if any(v is None for v in values) else max(v for v in values if v is not None)


def _first_reaching(n_grid: tuple[int, ...], values: list[float]) -> int | None:
    return next((n for n, v in zip(n_grid, values, strict=True) if v >= TARGET_POWER), None)


def _resampled_counts(
    plan: SamplingPlan, entries: dict[tuple[str, str], EntryArrays], testable: list[HypothesisSpec],
    claims: list[ClaimSpec], n: int, settings: PowerSettings,
) -> dict[tuple[str, ClaimSpec | None, str], int]:
    """How many of the ``settings.reps`` resamples of ``n`` participants support each hypothesis ("verdict"),
    hold each claim ("holds") and reject in each test."""
    # One generator per (seed, N): the powers at an N do not depend on which other N are in the grid.
    rng = np.random.default_rng([settings.seed, n])
    chunk = max(1, min(settings.reps, CHUNK_VALUES // (3 * n)))
    counts: dict[tuple[str, ClaimSpec | None, str], int] = {}
    done = 0
    while done < settings.reps:
        size = min(chunk, settings.reps - done)
        outcomes = claim_outcomes(entries, claims, plan.draw(n, size, rng), settings.options)
        for h in testable:
            supported = np.ones(size, bool)
            for claim in h.claims:
                for key, value in outcomes[claim].items():
                    counts[(h.code, claim, key)] = counts.get((h.code, claim, key), 0) + int(value.sum())
                supported &= outcomes[claim]["holds"]
            counts[(h.code, None, VERDICT)] = counts.get((h.code, None, VERDICT), 0) + int(supported.sum())
        done += size
    return counts


@dataclass
class _Analytic:
    """Analytic power per (label, n), and per label the N for 80 % (whole blocks) or None."""

    values: dict[tuple[TestLabel, int], float]
    n80: dict[TestLabel, int | None]


def _analytic(
    results: StudyResults, testable: list[HypothesisSpec], n_grid: tuple[int, ...], options: AnalysisOptions,
    block: int,
) -> _Analytic:
    """pingouin's power for every test of every testable claim, from the source's effect sizes."""
    values: dict[tuple[TestLabel, int], float] = {}
    n80: dict[TestLabel, int | None] = {}
    for h in testable:
        for claim in h.claims:
            entry = results.entry(claim.task, claim.measure)
            assert entry is not None  # a testable claim has its entry
            lower = results.data.vocabulary.measure(claim.measure).lower_is_better
            labels = _labels(h, claim, options.margin_pct)
            for key, label in labels.items():
                if key == "holds":
                    continue
                power_at = _power_function(entry, claim, key, lower, options)
                for n in n_grid:
                    values[(label, n)] = power_at(n)
                solved = power_at(None)
                # pingouin solves for a real N; a study enrols whole blocks.
                n80[label] = None if not math.isfinite(solved) else max(block, -(-math.ceil(solved) // block) * block)
    return _Analytic(values, n80)


def _power_function(
    entry: Entry, claim: ClaimSpec, test: str, lower: bool, options: AnalysisOptions,
) -> Callable[[int | None], float]:
    """power(n) of one test from the source's entry; power(None) solves for the N of 80 % (NaN if never)."""
    alpha = options.alpha
    wide = entry.data.pivot(index="participant", columns="treatment", values="value")
    sa, sb = entry.spelled(claim.a), entry.spelled(claim.b)
    d = (wide[sa] - wide[sb]).to_numpy(float)
    sd = float(np.std(d, ddof=1)) if len(d) > 1 else math.nan
    if test == "rm_anova":
        rm = entry.record["rm_anova"] or {}
        eta = rm.get("ng2")
        corr = wide.corr().to_numpy()
        mean_corr = float(np.nanmean(corr[~np.eye(len(corr), dtype=bool)])) if len(corr) > 1 else 0.0
        mean_corr = float(np.clip(mean_corr if math.isfinite(mean_corr) else 0.0, -0.99, 0.99))
        eps = rm.get("eps_gg") if entry.sphericity_violated(alpha) else 1.0
        if eta is None or not 0 < eta < 1 or eps is None:
            return lambda n: math.nan

        def rm_power(n: int | None) -> float:
            return _quiet(pg.power_rm_anova, eta_squared=eta, m=len(wide.columns), n=n, alpha=alpha, corr=mean_corr,
                          epsilon=eps, power=None if n is not None else TARGET_POWER)
        return rm_power
    if test == "paired_t":
        pairs = math.comb(len(wide.columns), 2)
        level = alpha / 2 / (pairs if options.correction != "none" else 1)
        effect = (-1.0 if lower else 1.0) * float(np.mean(d)) / sd if sd > 0 else math.nan
        alternative = "greater"
    else:
        ref_mean = float(wide[sb].mean())
        margin = options.margin_pct / 100.0 * ref_mean
        effect = (float(np.mean(d)) - margin if lower else float(np.mean(d)) + margin) / sd if sd > 0 else math.nan
        level, alternative = alpha, ("less" if lower else "greater")
    if not math.isfinite(effect):
        return lambda n: math.nan

    def t_power(n: int | None) -> float:
        return _quiet(pg.power_ttest, d=effect, n=n, alpha=level, contrast="paired", alternative=alternative,
                      power=None if n is not None else TARGET_POWER)
    return t_power


def _quiet(fn: Callable[..., float], **kwargs: object) -> float:
    """Call a pingouin power function without its solver's warnings; NaN where it cannot solve."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        try:
            value = float(fn(**kwargs))
        except (ValueError, ZeroDivisionError):
            return math.nan
    return value
