"""The paper's hypotheses H1-H5 (section V), each judged from the results in plain sentences.

A hypothesis is a list of claims; a claim holds, fails, or cannot be tested (the data lack a task, a
treatment or a measure it needs, and the claim says which). The verdict: "supported" when every claim
holds, "not supported" when none does, "partly supported (k of n claims)" in between, "cannot be tested"
when no claim can be tested.

"A is better than B" follows the paper's procedure: the omnibus ANOVA (``options.anova``) rejects at alpha,
and the post-hoc paired t-test of A and B (``options.correction``) rejects at alpha, with the difference on
A's better side (lower time, input and frustration; higher for the other items). For the Likert items the
Wilcoxon signed-rank test (Holm) is quoted beside it. "A is not inferior to B" is the non-inferiority test
at ``options.margin_pct`` (``analysis.equivalence``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from analysis import apa
from analysis.equivalence import noninferiority
from analysis.parametric import InsufficientData
from analysis.results import DV, SUBJECT, WITHIN, Entry, StudyResults

INCOMPLETE_OR_INACCURATE: tuple[str, ...] = ("deceptive_grasping", "shelving")


@dataclass(frozen=True)
class Claim:
    """One testable statement: holds is True, False, or None (cannot be tested; ``text`` says why).
    effect_dz: Cohen's d_z of the claim's pair (a - b), signed so that positive favours ``a`` (lower time or
    input, higher ratings); None when the pair was not computed."""

    text: str
    holds: bool | None
    effect_dz: float | None = None


def _effect(entry: Entry, a: str, b: str, lower_is_better: bool) -> float | None:
    row = entry.pair(a, b)
    if row is None or row["dz"] is None:
        return None
    return -float(row["dz"]) if lower_is_better else float(row["dz"])


@dataclass(frozen=True)
class Hypothesis:
    """H1-H5: ``code``, the ``statement`` (the paper's), its claims and the verdict."""

    code: str
    statement: str
    claims: list[Claim] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        tested = [c for c in self.claims if c.holds is not None]
        if not tested:
            return "cannot be tested"
        held = sum(1 for c in tested if c.holds)
        if held == len(tested) == len(self.claims):
            return "supported"
        if held == 0:
            return "not supported"
        return f"partly supported ({held} of {len(self.claims)} claims)"


@dataclass(frozen=True)
class ClaimSpec:
    """What one claim states, before any data: ``kind`` "better" (``a`` is better than ``b``: the gated
    post-hoc procedure) or "not_inferior" (``a`` is not inferior to ``b`` at the options' margin), on
    ``measure`` in ``task`` (canonical keys)."""

    kind: str
    task: str
    measure: str
    a: str
    b: str


@dataclass(frozen=True)
class HypothesisSpec:
    """One hypothesis before any data: its ``code``, the paper's ``statement`` and its claims."""

    code: str
    statement: str
    claims: tuple[ClaimSpec, ...]


def better_holds(gate_p: Any, p: Any, mean_diff: Any, lower_is_better: bool, alpha: float) -> Any:
    """The decision of a "better" claim: the omnibus test rejects (``gate_p`` < alpha), the post-hoc test
    rejects (``p`` < alpha) and the difference a - b (``mean_diff``) lies on a's better side. Floats give a
    bool; numpy arrays (one value per resample) an array of them. A NaN p never rejects."""
    on_better_side = mean_diff < 0 if lower_is_better else mean_diff > 0
    return (gate_p < alpha) & (p < alpha) & on_better_side


def _lookup(results: StudyResults, task: str, measure: str, *treatments: str) -> tuple[Entry | None, str]:
    data = results.data
    if task not in data.tasks:
        return None, f"the data have no task {task!r}"
    entry = results.entry(task, measure)
    failed = [cell for cell in data.unsuccessful if cell[1] == task]
    if entry is None:
        if failed:  # time and input come from the attempt that counts: without one there is no row at all
            return None, (f"no attempt in {data.spell(task)} succeeded (all {len(failed)} participant x treatment "
                          f"trials failed), and {data.spell(measure)} is measured on the successful attempt")
        return None, f"the data have no measure {measure!r} in {data.spell(task)}"
    for t in treatments:
        if entry.spelled(t) is None:
            return None, f"the data have no treatment {t!r} in {data.spell(task)}"
        in_cell = data.measures[(data.measures["task_key"] == task) & (data.measures["treatment_key"] == t)
                                & (data.measures["measure_key"] == measure)]
        failed_here = [cell for cell in failed if cell[2] == t]
        if failed_here and in_cell["value"].isna().all():
            return None, (f"no attempt under {data.spell(t)} in {data.spell(task)} succeeded (all "
                          f"{len(failed_here)} participants' attempts failed), and {data.spell(measure)} is "
                          "measured on the successful attempt")
    return entry, ""


def _means(entry: Entry, unit: str, *keys: str) -> str:
    parts = []
    for key in keys:
        stats = entry.record["treatments"][entry.treatment_keys.index(key)]
        u = f" {unit}" if unit else ""
        parts.append(f"{stats['treatment']} M = {apa.number(stats['mean'])}{u} (SE {apa.number(stats['se'])})")
    return ", ".join(parts)


def better(results: StudyResults, task: str, measure: str, a: str, b: str) -> Claim:
    """Claim: treatment ``a`` is better than ``b`` on ``measure`` in ``task`` (keys)."""
    o = results.options
    spell = results.data.spell
    if measure not in results.data.vocabulary:
        return Claim(f"{spell(a)} was rated better on {spell(measure)} than {spell(b)} in {spell(task)}: cannot be "
                     f"tested: the study's questionnaire has no item {measure!r}.", None)
    info = results.data.vocabulary.measure(measure)
    entry, why = _lookup(results, task, measure, a, b)
    word = {"time_s": "took less time than", "input_magnitude": "needed less input than"}.get(
        measure, f"was rated {'lower' if info.lower_is_better else 'higher'} on {spell(measure)} than")
    if entry is None:
        return Claim(f"{spell(a)} {word} {spell(b)} in {spell(task)}: cannot be tested: {why}.", None)
    sa, sb = entry.spelled(a), entry.spelled(b)
    effect = _effect(entry, a, b, info.lower_is_better)
    head = f"{entry.record['task']}: {sa} {word} {sb} (n = {entry.record['n']}; {_means(entry, info.unit, a, b)})"
    gate = entry.omnibus_p(o.anova, o.alpha)
    corrected = o.anova == "rm" and entry.sphericity_violated(o.alpha)
    label = "repeated-measures ANOVA" if o.anova == "rm" else "between-subjects ANOVA (the paper's method)"
    test = entry.record["rm_anova" if o.anova == "rm" else "between_anova"]
    omnibus = f"{label} {apa.anova(test, o.anova, corrected)}"
    if gate is None:
        # No note: the test ran but its p is undefined (values that do not vary, or too large to square).
        why = "; ".join(entry.record["notes"]) or "its p is undefined: the values do not vary between the " \
            "treatments, or are too large to compute with"
        return Claim(f"{head}: the ANOVA could not be computed ({why}).", None, effect)
    if gate >= o.alpha:
        return Claim(f"{head}: {omnibus}; the ANOVA does not reject, so no pairwise test is read: not shown.", False,
                     effect)
    row = entry.pair(a, b)
    if row is None or row[o.p_column] is None:
        return Claim(f"{head}: {omnibus}; the paired t-test could not be computed.", None, effect)
    significant = row[o.p_column] < o.alpha
    corr = {"none": "uncorrected", "holm": "Holm", "bonferroni": "Bonferroni"}[o.correction]
    sentence = f"{head}: {omnibus}; paired {apa.t_test(row, o.p_column, info.unit, p_label=corr)}"
    if info.likert:
        wil = next((w for w in entry.record["wilcoxon"] if {w["a"], w["b"]} == {sa, sb}), None)
        if wil is not None:
            sentence += f"; Wilcoxon W = {apa.number(wil['W'], 1)}, {apa.p_value(wil['p_holm'])} (Holm)"
    if better_holds(gate, row[o.p_column], row["mean_diff"], info.lower_is_better, o.alpha):
        return Claim(f"{sentence}: shown.", True, effect)
    if significant:
        return Claim(f"{sentence}: the difference is significant but goes the other way: not shown.", False,
                     effect)
    return Claim(f"{sentence}: the difference is not significant: not shown.", False, effect)


def not_inferior(results: StudyResults, task: str, measure: str, a: str, b: str) -> Claim:
    """Claim: treatment ``a`` is not inferior to ``b`` on ``measure`` in ``task``, at the options' margin."""
    o = results.options
    info = results.data.vocabulary.measure(measure)  # time and input: never missing from a vocabulary
    entry, why = _lookup(results, task, measure, a, b)
    if entry is None:
        spell = results.data.spell
        what = f"{spell(a)} not inferior to {spell(b)} in {spell(task)} ({spell(measure)})"
        return Claim(f"{what}: cannot be tested: {why}.", None)
    sa, sb = entry.spelled(a), entry.spelled(b)
    assert sa is not None and sb is not None  # _lookup returns no entry that lacks either
    try:
        ni = noninferiority(entry.data, DV, WITHIN, SUBJECT, sa, sb, o.margin_pct, info.lower_is_better, o.alpha)
    except InsufficientData as exc:
        return Claim(f"{entry.record['task']}: {sa} not inferior to {sb}: cannot be tested: {exc}.", None)
    u = f" {info.unit}" if info.unit else ""
    conf = (1 - 2 * o.alpha) * 100
    sentence = (
        f"{entry.record['task']}: {sa} not inferior to {sb} on {entry.record['measure']} "
        f"at a {o.margin_pct:g} % margin "
        f"({apa.number(ni['margin'])}{u}; {ni['direction']}): {sa} - {sb} = {apa.number(ni['mean_diff'])}{u} "
        f"({apa.number(ni['mean_diff_pct'], 1)} % of {sb}), {conf:g} % CI [{apa.number(ni['ci_low'])}, "
        f"{apa.number(ni['ci_high'])}]{u}, one-sided t({apa.df_value(ni['df'])}) = {apa.number(ni['t'])}, "
        f"{apa.p_value(ni['p'])}; the data support a margin of {apa.number(ni['smallest_margin_pct'], 1)} % "
        f"({apa.number(ni['smallest_margin'])}{u})"
    )
    return Claim(f"{sentence}: {'shown' if ni['noninferior'] else 'not shown'}.", bool(ni["noninferior"]),
                 _effect(entry, a, b, info.lower_is_better))


HYPOTHESES: tuple[HypothesisSpec, ...] = (
    HypothesisSpec(
        "H1",
        "In pick and place, VOSA takes less time than Teleop and is not inferior to SAG (SAG with accurate "
        "knowledge of every intent).",
        (ClaimSpec("better", "pick_and_place", "time_s", "vosa", "teleop"),
         ClaimSpec("not_inferior", "pick_and_place", "time_s", "vosa", "sag")),
    ),
    HypothesisSpec(
        "H2",
        "In pick and place, VOSA requires less human input than Teleop and is not inferior to SAG.",
        (ClaimSpec("better", "pick_and_place", "input_magnitude", "vosa", "teleop"),
         ClaimSpec("not_inferior", "pick_and_place", "input_magnitude", "vosa", "sag")),
    ),
    HypothesisSpec(
        "H3",
        "VOSA is superior to SAG (less time, less input) when SAG's knowledge of the intents is incomplete "
        "(deceptive grasping) or inaccurate (shelving).",
        tuple(ClaimSpec("better", t, m, "vosa", "sag")
              for t in INCOMPLETE_OR_INACCURATE for m in ("time_s", "input_magnitude")),
    ),
    HypothesisSpec(
        "H4",
        "Participants rate VOSA better than SAG at recognising the objective in deceptive grasping and "
        "shelving.",
        tuple(ClaimSpec("better", t, "recognition", "vosa", "sag") for t in INCOMPLETE_OR_INACCURATE),
    ),
    HypothesisSpec(
        "H5",
        "Participants rate VOSA more helpful than SAG in deceptive grasping and shelving.",
        tuple(ClaimSpec("better", t, "helpfulness", "vosa", "sag") for t in INCOMPLETE_OR_INACCURATE),
    ),
)


def judge(results: StudyResults, spec: ClaimSpec) -> Claim:
    """The claim ``spec`` judged on ``results``."""
    rule = better if spec.kind == "better" else not_inferior
    return rule(results, spec.task, spec.measure, spec.a, spec.b)


def evaluate(results: StudyResults) -> list[Hypothesis]:
    """H1-H5 of the paper (``HYPOTHESES``), judged on ``results`` (task names pick_and_place,
    deceptive_grasping, shelving; treatments teleop, sag, vosa; all matched without case)."""
    return [Hypothesis(h.code, h.statement, [judge(results, c) for c in h.claims]) for h in HYPOTHESES]
