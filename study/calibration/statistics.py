"""The statistics a calibration target names, computed from one (simulated) pilot's tables.

A target is a statistic of a pilot's data that the paper reports: ``between_f`` (the paper's between-subjects
F(2, N - 3) of a task's measure), ``mean`` (a treatment's mean of a measure: time in s, input magnitude, a Likert
item's cell mean), ``mean_difference_pct`` and ``noninferiority_margin_pct`` (the non-inferiority test's mean
difference and smallest supported margin, in % of the reference's mean), ``posthoc_p`` (the paired two-tailed
t-test's p between two treatments), ``failures`` (failed attempts of a treatment in a task), ``significant_items``
(how many Likert items' repeated-measures ANOVA rejects at alpha in a task), ``preference_share`` (the share of
participants preferring a treatment in a task), ``always_preferred_mean`` (the mean of a measure under a
treatment, over every task, among the participants who preferred one treatment in every task: the paper's three
who always preferred Teleop) and ``mode_switch_share`` (the share of a treatment's attempt time spent switching
joystick modes, Herlant et al. 2016's 17.4 %).

Each is computed the way the analysis computes it (``analysis.parametric``, ``analysis.equivalence``: on the
participants with a value under every treatment of the task) from ``PilotTables``: the measures, failed attempts,
preferences and mode-switch shares of one pilot, read from a study database (``PilotTables.from_database``) or
made by a stand-in simulator. A statistic that the data cannot give (too few participants, no such participant)
is NaN; the fit leaves such a simulation out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

SUBJECT, WITHIN, DV = "participant", "treatment", "value"
MEASURE_COLUMNS: tuple[str, ...] = ("participant", "task", "treatment", "measure", "value")


@dataclass(frozen=True)
class StatisticKind:
    """One kind of statistic: the target keys it needs (besides ``value``), the optional ones with their
    defaults, a template for its description, and how the fit sees it (``log``: F and p values are skewed and
    positive, so the network is given their logarithm)."""

    needs: tuple[str, ...]
    describe: str
    transform: str = "identity"
    optional: Mapping[str, float] = field(default_factory=dict)


STATISTICS: dict[str, StatisticKind] = {
    "between_f": StatisticKind(("task", "measure"), "between-subjects F of {measure} in {task}", "log"),
    "mean": StatisticKind(("task", "treatment", "measure"), "mean {measure} of {treatment} in {task}"),
    "mean_difference_pct": StatisticKind(("task", "measure", "treatment", "reference"),
                                         "{treatment} - {reference} {measure} in {task}, % of {reference}'s mean"),
    "noninferiority_margin_pct": StatisticKind(("task", "measure", "treatment", "reference"),
                                               "smallest non-inferiority margin of {treatment} vs {reference}, "
                                               "{measure} in {task}, %"),
    "posthoc_p": StatisticKind(("task", "measure", "treatment", "reference"),
                               "paired t-test p of {treatment} vs {reference}, {measure} in {task}", "log"),
    "failures": StatisticKind(("task", "treatment"), "failed attempts of {treatment} in {task}"),
    "significant_items": StatisticKind(("task",), "questionnaire items differing in {task} (RM-ANOVA p < alpha)",
                                       optional={"alpha": 0.05}),
    "preference_share": StatisticKind(("task", "treatment"), "share preferring {treatment} in {task}"),
    "always_preferred_mean": StatisticKind(("preferred", "treatment", "measure"),
                                           "mean {measure} of {treatment} among those always preferring "
                                           "{preferred}"),
    "mode_switch_share": StatisticKind(("treatment",), "share of {treatment} time switching modes"),
}
# The floor of a logged statistic (an F or p of 0 would be minus infinity).
LOG_FLOOR = 1e-6


@dataclass(frozen=True)
class PilotTables:
    """What the statistics need of one pilot.

    measures: one row per participant x task x treatment x measure (columns ``MEASURE_COLUMNS``, canonical keys;
    time in s, input magnitude in 0.1 s at full deflection, Likert items on their scale). failures: one row per
    failed attempt in a task (columns participant, task, treatment). preferences: participant, task, preference
    (a treatment key or "no preference"). mode_switch: {treatment: share of its attempt time spent switching
    modes}, computed on demand (it reads every trajectory). likert: the Likert item keys. lower_is_better: the
    measures whose lower values are better (time, input, frustration).
    """

    measures: pd.DataFrame
    failures: pd.DataFrame
    preferences: pd.DataFrame
    likert: tuple[str, ...]
    lower_is_better: frozenset[str]
    mode_switch: Callable[[str], float] = field(default=lambda treatment: math.nan)

    @classmethod
    def from_database(cls, db_path: Path | str) -> PilotTables:
        """The tables of a study database (a pilot's, or real participants'), read with the analysis's own
        reader (the attempt that counts per cell: the successful one)."""
        import sqlite3

        from analysis.data import read_database
        from study.mode_switching import mode_switch_share

        data = read_database(db_path)
        m = data.measures
        measures = pd.DataFrame({"participant": m["participant"].astype(str), "task": m["task_key"],
                                 "treatment": m["treatment_key"], "measure": m["measure_key"],
                                 "value": m["value"].astype(float)})
        conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
        try:
            rows = conn.execute("SELECT code, task, treatment FROM attempts WHERE block = 'task' AND "
                                "outcome = 'failure'").fetchall()
        finally:
            conn.close()
        failures = pd.DataFrame(rows, columns=["participant", "task", "treatment"])
        if data.preferences is not None:
            p = data.preferences
            preferences = pd.DataFrame({"participant": p["participant"].astype(str), "task": p["task_key"],
                                        "preference": p["preference_key"]})
        else:
            preferences = pd.DataFrame(columns=["participant", "task", "preference"])
        vocabulary = data.vocabulary
        shares: dict[str, float] = {}

        def mode_switch(treatment: str) -> float:
            if treatment not in shares:
                shares[treatment] = mode_switch_share(db_path, treatment=treatment).share
            return shares[treatment]

        return cls(measures, failures, preferences, vocabulary.likert_keys,
                   frozenset(x.key for x in vocabulary if x.lower_is_better), mode_switch)


def _task_measure(tables: PilotTables, task: str, measure: str) -> pd.DataFrame:
    """The complete cases of a task's measure: participants with a value under every treatment of the task."""
    from analysis.parametric import complete_cases

    m = tables.measures
    rows = m[(m["task"] == task) & (m["measure"] == measure)]
    if rows.empty:
        return rows[[SUBJECT, WITHIN, DV]]
    treatments = sorted(set(m.loc[(m["task"] == task) & m[DV].notna(), WITHIN]))
    long, _ = complete_cases(rows, DV, WITHIN, SUBJECT, levels=treatments)
    return long


def _mean(long: pd.DataFrame, treatment: str) -> float:
    values = long.loc[long[WITHIN] == treatment, DV]
    return float(values.mean()) if len(values) else math.nan


def _noninferiority(tables: PilotTables, target: Mapping[str, object], field_name: str) -> float:
    from analysis.equivalence import noninferiority
    from analysis.parametric import InsufficientData

    measure = str(target["measure"])
    long = _task_measure(tables, str(target["task"]), measure)
    try:
        result = noninferiority(long, DV, WITHIN, SUBJECT, str(target["treatment"]), str(target["reference"]),
                                margin_pct=10.0, lower_is_better=measure in tables.lower_is_better)
    except InsufficientData:
        return math.nan
    return float(result[field_name])  # type: ignore[literal-required]


def compute(statistic: str, target: Mapping[str, object], tables: PilotTables) -> float:
    """The value of ``statistic`` (a key of ``STATISTICS``) with the target's keys (task, treatment, ...) on
    ``tables``; NaN when the data cannot give it."""
    from analysis.parametric import InsufficientData, between_anova, rm_anova

    def key(name: str) -> str:
        return str(target[name])

    if statistic == "between_f":
        long = _task_measure(tables, key("task"), key("measure"))
        try:
            return float(between_anova(long, DV, WITHIN)["F"])
        except InsufficientData:
            return math.nan
    if statistic == "mean":
        return _mean(_task_measure(tables, key("task"), key("measure")), key("treatment"))
    if statistic == "mean_difference_pct":
        return _noninferiority(tables, target, "mean_diff_pct")
    if statistic == "noninferiority_margin_pct":
        return _noninferiority(tables, target, "smallest_margin_pct")
    if statistic == "posthoc_p":
        from scipy import stats

        long = _task_measure(tables, key("task"), key("measure"))
        wide = long.pivot(index=SUBJECT, columns=WITHIN, values=DV)
        if key("treatment") not in wide or key("reference") not in wide or len(wide) < 2:
            return math.nan
        a, b = wide[key("treatment")].to_numpy(float), wide[key("reference")].to_numpy(float)
        if np.allclose(a - b, (a - b)[0]):
            return 0.0 if not math.isclose(float((a - b)[0]), 0.0) else 1.0
        return float(stats.ttest_rel(a, b).pvalue)
    if statistic == "failures":
        fails = tables.failures
        return float(((fails["task"] == key("task")) & (fails["treatment"] == key("treatment"))).sum())
    if statistic == "significant_items":
        alpha = float(target.get("alpha", 0.05))  # type: ignore[arg-type]
        count = 0
        for item in tables.likert:
            long = _task_measure(tables, key("task"), item)
            if long.empty:
                continue
            try:
                p = rm_anova(long, DV, WITHIN, SUBJECT)["p"]
            except InsufficientData:
                continue
            count += bool(np.isfinite(p) and p < alpha)
        return float(count)
    if statistic == "preference_share":
        prefs = tables.preferences
        in_task = prefs[prefs["task"] == key("task")]
        return float((in_task["preference"] == key("treatment")).mean()) if len(in_task) else math.nan
    if statistic == "always_preferred_mean":
        prefs = tables.preferences
        if prefs.empty:
            return math.nan
        always = [code for code, rows in prefs.groupby("participant")
                  if set(rows["preference"]) == {key("preferred")}]
        m = tables.measures
        rows = m[m[SUBJECT].isin(always) & (m[WITHIN] == key("treatment")) & (m["measure"] == key("measure"))]
        values = rows[DV].dropna()
        return float(values.mean()) if len(values) else math.nan
    if statistic == "mode_switch_share":
        return float(tables.mode_switch(key("treatment")))
    raise KeyError(statistic)


def transformed(statistic: str, value: float) -> float:
    """The value as the fit sees it: the logarithm for the ``log`` kinds (floored at ``LOG_FLOOR``)."""
    if STATISTICS[statistic].transform == "log" and math.isfinite(value):
        return math.log(max(value, LOG_FLOOR))
    return value


def compute_all(targets: Sequence[Mapping[str, object]], tables: PilotTables) -> list[float]:
    """``compute`` for each target (mappings with a ``statistic`` and its keys), in order."""
    return [compute(str(t["statistic"]), t, tables) for t in targets]
