"""The composition: every test for every task and measure, in the shape of ``results.json``.

``analyze(data, options)`` runs, per task and measure, on the participants with a value under every
treatment of that task (the others are dropped from that test, and ``dropped`` says who and why): the
repeated-measures ANOVA, the paper's between-subjects ANOVA, the post-hoc paired t-tests, the
non-inferiority test of ``options.treatment`` against ``options.reference``, and, for the Likert items,
Friedman and pairwise Wilcoxon. A test that cannot run on the data is ``null`` with the reason in ``notes``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import pandas as pd

from analysis.data import StudyData
from analysis.equivalence import NonInferiority, noninferiority
from analysis.measures import treatment_key
from analysis.nonparametric import friedman
from analysis.options import AnalysisOptions
from analysis.pairwise import paired_ttests, pairwise_wilcoxon
from analysis.parametric import InsufficientData, between_anova, complete_cases, rm_anova

SUBJECT, WITHIN, DV = "participant", "treatment", "value"
T = TypeVar("T")


@dataclass(eq=False)
class Entry:
    """One task x measure: ``record`` is its results.json object (the data's spellings); ``data`` the long
    table of the complete cases it was computed on (participant, treatment, value); ``task_key``,
    ``measure_key``, ``treatment_keys`` the canonical names (treatment_keys[i] is spelled
    ``record["treatments"][i]["treatment"]``)."""

    task_key: str
    measure_key: str
    treatment_keys: list[str]
    record: dict[str, Any]
    data: pd.DataFrame

    def spelled(self, key: str) -> str | None:
        """The data's spelling of a treatment key in this entry, or None when the task lacks it."""
        for k, t in zip(self.treatment_keys, self.record["treatments"], strict=True):
            if k == key:
                return str(t["treatment"])
        return None

    def omnibus_p(self, kind: str, alpha: float) -> float | None:
        """The p that gates the post-hoc tests: the between-subjects ANOVA's for kind "between"; for "rm",
        the Greenhouse-Geisser corrected p when Mauchly's test rejects sphericity at alpha, else the plain p."""
        test = self.record["between_anova" if kind == "between" else "rm_anova"]
        if test is None:
            return None
        p = test["p_gg"] if kind != "between" and self.sphericity_violated(alpha) else test["p"]
        return None if p is None else float(p)

    def pair(self, a_key: str, b_key: str) -> dict[str, Any] | None:
        """The post-hoc row of treatments (a, b) oriented as a - b (t, mean_diff and the CI flipped when the
        stored row is b - a), or None when the task lacks either treatment."""
        a, b = self.spelled(a_key), self.spelled(b_key)
        for row in self.record["posthoc"]:
            if (row["a"], row["b"]) == (a, b):
                return dict(row)
            if (row["a"], row["b"]) == (b, a):
                flipped = dict(row, a=a, b=b)
                for key in ("t", "mean_diff", "dz"):
                    flipped[key] = None if row[key] is None else -row[key]
                flipped["ci_low"] = None if row["ci_high"] is None else -row["ci_high"]
                flipped["ci_high"] = None if row["ci_low"] is None else -row["ci_low"]
                return flipped
        return None

    def differs(self, a_key: str, b_key: str, options: AnalysisOptions) -> bool:
        """a and b differ significantly: the omnibus test (``options.anova``) rejects at alpha and so does
        their post-hoc test under ``options.correction`` (the paper's gated procedure)."""
        gate = self.omnibus_p(options.anova, options.alpha)
        row = self.pair(a_key, b_key)
        if gate is None or row is None or row[options.p_column] is None:
            return False
        return gate < options.alpha and row[options.p_column] < options.alpha

    def sphericity_violated(self, alpha: float) -> bool:
        """Mauchly's test rejects sphericity at alpha (never with two treatments)."""
        test = self.record["rm_anova"]
        return test is not None and test["mauchly_p"] is not None and test["mauchly_p"] < alpha


@dataclass(eq=False)
class StudyResults:
    """Every entry, in task order then measure order, with the data and options that produced them."""

    data: StudyData
    options: AnalysisOptions
    entries: list[Entry] = field(default_factory=list)

    def entry(self, task_key: str, measure_key: str) -> Entry | None:
        """The entry of a task and measure (canonical keys), or None when the data lack it."""
        for e in self.entries:
            if e.task_key == task_key and e.measure_key == measure_key:
                return e
        return None


def analyze(data: StudyData, options: AnalysisOptions) -> StudyResults:
    """Run every test for every task and measure of ``data`` (see the module docstring)."""
    results = StudyResults(data=data, options=options)
    m = data.measures
    nonmissing = m[m["value"].notna()]
    for task in data.tasks:
        in_task = m[m["task_key"] == task]
        # The treatments of a task are those anyone has a value for; a participant lacking one is dropped.
        treatments = [t for t in data.treatments if t in set(nonmissing.loc[nonmissing["task_key"] == task,
                                                                              "treatment_key"])]
        for measure in data.measure_keys:
            rows = in_task[in_task["measure_key"] == measure]
            if rows.empty:
                continue
            results.entries.append(_entry(data, options, task, measure, treatments, rows))
    return results


def _entry(
    data: StudyData, options: AnalysisOptions, task: str, measure: str, treatments: list[str], rows: pd.DataFrame
) -> Entry:
    info = data.vocabulary.measure(measure)
    spelled = [data.spell(t) for t in treatments]
    long = pd.DataFrame({
        SUBJECT: rows["participant"].to_numpy(),
        WITHIN: rows["treatment_key"].map(data.spell).to_numpy(),
        DV: rows["value"].to_numpy(float),
    })
    # Everyone in the data is expected in every task: a participant with no row at all is dropped too.
    everyone = pd.DataFrame({SUBJECT: data.participants, WITHIN: spelled[0] if spelled else "", DV: np.nan})
    complete, dropped = complete_cases(pd.concat([long, everyone], ignore_index=True), DV, WITHIN, SUBJECT, spelled)
    notes: list[str] = []

    def attempt(name: str, fn: Callable[[], T]) -> T | None:
        try:
            return fn()
        except InsufficientData as exc:
            notes.append(f"{name}: not computed: {exc}")
            return None

    record: dict[str, Any] = {
        "task": data.spell(task),
        "measure": data.spell(measure),
        "n": int(complete[SUBJECT].nunique()),
        "direction": "lower is better" if info.lower_is_better else "higher is better",
        "treatments": _describe(complete, spelled),
        "dropped": [{"participant": p, "reason": r} for p, r in dropped],
        "rm_anova": attempt("rm_anova", lambda: rm_anova(complete, DV, WITHIN, SUBJECT)),
        "between_anova": attempt("between_anova", lambda: between_anova(complete, DV, WITHIN)),
    }
    posthoc = attempt("posthoc", lambda: paired_ttests(complete, DV, WITHIN, SUBJECT, spelled))
    record["posthoc"] = [] if posthoc is None else posthoc.to_dict("records")
    record["noninferiority"] = attempt("noninferiority", lambda: _noninferiority(complete, treatments, spelled,
                                                                                  info.lower_is_better, options))
    if info.likert:
        record["friedman"] = attempt("friedman", lambda: friedman(complete, DV, WITHIN, SUBJECT))
        wilcoxon = attempt("wilcoxon", lambda: pairwise_wilcoxon(complete, DV, WITHIN, SUBJECT, spelled))
        record["wilcoxon"] = [] if wilcoxon is None else wilcoxon.to_dict("records")
    else:
        # Friedman and Wilcoxon are for the ordinal items; time and input get the parametric tests only.
        record["friedman"] = None
        record["wilcoxon"] = []
    record["notes"] = notes
    return Entry(task, measure, treatments, _clean(record), complete)


def _noninferiority(
    complete: pd.DataFrame, treatments: list[str], spelled: list[str], lower_is_better: bool,
    options: AnalysisOptions,
) -> NonInferiority:
    keys = {treatment_key(options.treatment): "treatment", treatment_key(options.reference): "reference"}
    chosen = {}
    for key, role in keys.items():
        if key not in treatments:
            raise InsufficientData(f"this task has no {role} {getattr(options, role)!r}")
        chosen[role] = spelled[treatments.index(key)]
    return noninferiority(complete, DV, WITHIN, SUBJECT, chosen["treatment"], chosen["reference"],
                          options.margin_pct, lower_is_better, options.alpha)


def _describe(complete: pd.DataFrame, spelled: list[str]) -> list[dict[str, Any]]:
    """Mean, SD and standard error (SD / sqrt(n)) per treatment over the complete cases."""
    grouped = complete.groupby(WITHIN, sort=False)[DV]
    stats = grouped.agg(["count", "mean", "std"])
    out = []
    for t in spelled:
        if t in stats.index:
            count, mean, sd = (float(v) for v in stats.loc[t, ["count", "mean", "std"]].to_numpy(dtype=float))
            n = int(count)
        else:
            n, mean, sd = 0, float("nan"), float("nan")
        out.append({"treatment": t, "n": n, "mean": mean, "sd": sd,
                    "se": sd / math.sqrt(n) if n > 1 else float("nan")})
    return out


def _clean(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python, NaN and infinities to None (JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def results_json(results: StudyResults) -> str:
    """The text of results.json: settings, data summary, and one object per task and measure (``results``).

    Every mean difference is ``a - b`` for its pair (a, b); the non-inferiority difference is treatment -
    reference. p values are two-sided except the non-inferiority test's (one-sided at alpha).
    """
    data, options = results.data, results.options
    document = {
        "source": data.source,
        "settings": {
            "alpha": options.alpha,
            "correction": options.correction,
            "anova": options.anova,
            "margin_pct": options.margin_pct,
            "noninferiority_treatment": options.treatment,
            "noninferiority_reference": options.reference,
            "attempt_rule": options.attempt,
        },
        "data": {
            "participants": len(data.participants),
            "tasks": [data.spell(t) for t in data.tasks],
            "treatments": [data.spell(t) for t in data.treatments],
            "simulated": data.simulated,
            "attempts": data.attempt_summary,
            "attempt_notes": list(data.attempt_notes),
            "ignored_measures": list(data.ignored_measures),
        },
        "results": [e.record for e in results.entries],
    }
    return json.dumps(_clean(document), indent=2, allow_nan=False) + "\n"
