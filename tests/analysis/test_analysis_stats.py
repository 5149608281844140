"""Every statistic against published or hand-worked values.

Published: pingouin's documented ``rm_anova`` example (``rm_anova_wide``: F(3, 24) = 5.200652,
p = .006557, ng2 = .346392, eps = .694329; its ``sphericity`` gives W = .306784, p = .163365) and Student's
sleep data (R's ``t.test(extra ~ group, data = sleep, paired = TRUE)``: t = -4.0621, df = 9,
p = .002833, 95 % CI [-2.4598858, -0.7001142], mean difference -1.58).

Hand-worked, 3 conditions x 6 subjects (HAND below):
    A = 1 2 3 2 1 3 (mean 2), B = 2 4 3 3 4 2 (mean 3), C = 6 6 6 7 5 6 (mean 6); grand mean 11/3.
    SS_effect = 6 [(2 - 11/3)^2 + (3 - 11/3)^2 + (6 - 11/3)^2] = 6 x 78/9 = 52.
    Subject means 3, 4, 4, 4, 10/3, 11/3: SS_subjects = 3 x 8/9 = 8/3.
    Sum of y^2 = 304, SS_total = 304 - 18 (11/3)^2 = 62; SS_error = 62 - 52 - 8/3 = 22/3.
    Repeated measures: F = (52/2) / ((22/3)/10) = 780/22 = 35.4545 on (2, 10); np2 = 52 / (52 + 22/3) = 156/178;
    ng2 = 52/62.
    Between subjects: SS_within = 62 - 52 = 10, F = 26 / (10/15) = 39 on (2, 15); np2 = 52/62.
    Paired A - B: d = -1 -2 0 -1 -3 1, mean -1, sd sqrt(2), se sqrt(2)/sqrt(6) = 1/sqrt(3): t = -sqrt(3) on 5 df,
    d_z = -1/sqrt(2).
    Friedman: rank sums A 7.5, B 10.5, C 18 (two subjects have ties): Q_untied = 12/(6*3*4) x 490.5 - 72 = 9.75,
    tie correction 1 - 6/144, Q = 9.75 / (138/144) = 10.1739 on 2 df; Kendall's W = Q / (n (k - 1)) = 0.84783.
    Wilcoxon A vs B: nonzero |d| = 1 2 1 3 1 -> ranks 2 4 2 5 2; W+ = 2 (the one positive), W- = 13: W = 2,
    rank-biserial (W+ - W-) / 15 = -11/15.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats

from analysis.equivalence import noninferiority
from analysis.nonparametric import friedman
from analysis.pairwise import paired_ttests, pairwise_wilcoxon
from analysis.parametric import InsufficientData, between_anova, complete_cases, rm_anova

HAND = {"A": [1, 2, 3, 2, 1, 3], "B": [2, 4, 3, 3, 4, 2], "C": [6, 6, 6, 7, 5, 6]}
SLEEP_1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
SLEEP_2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


def long(columns: dict[str, list[float]]) -> pd.DataFrame:
    n = len(next(iter(columns.values())))
    return pd.DataFrame({
        "subject": [f"S{i}" for _ in columns for i in range(n)],
        "treatment": [name for name in columns for _ in range(n)],
        "value": [float(v) for values in columns.values() for v in values],
    })


@pytest.fixture
def hand() -> pd.DataFrame:
    return long(HAND)


def test_rm_anova_matches_pingouins_documented_example() -> None:
    wide = pg.read_dataset("rm_anova_wide")
    data = wide.reset_index().melt(id_vars="index", var_name="time", value_name="score")
    complete, dropped = complete_cases(data, "score", "time", "index")
    assert len(dropped) == 3  # three subjects have a NaN: listwise deletion leaves 9
    res = rm_anova(complete, "score", "time", "index")
    assert (res["n"], res["df1"], res["df2"]) == (9, 3, 24)
    assert res["F"] == pytest.approx(5.200652, abs=1e-6)
    assert res["p"] == pytest.approx(0.006557, abs=1e-6)
    assert res["ng2"] == pytest.approx(0.346392, abs=1e-6)
    assert res["eps_gg"] == pytest.approx(0.694329, abs=1e-6)
    assert res["mauchly_W"] == pytest.approx(0.306784, abs=1e-6)
    assert res["mauchly_p"] == pytest.approx(0.163365, abs=1e-6)
    # GG-corrected p: F on (eps df1, eps df2).
    assert res["p_gg"] == pytest.approx(stats.f.sf(5.200652, 3 * 0.694329, 24 * 0.694329), rel=1e-4)


def test_rm_anova_hand_worked(hand: pd.DataFrame) -> None:
    res = rm_anova(hand, "value", "treatment", "subject")
    assert (res["df1"], res["df2"], res["n"]) == (2, 10, 6)
    assert res["F"] == pytest.approx(780 / 22)
    assert res["p"] == pytest.approx(stats.f.sf(780 / 22, 2, 10))
    assert res["np2"] == pytest.approx(156 / 178)
    assert res["ng2"] == pytest.approx(52 / 62)
    assert 1 / 2 <= res["eps_gg"] <= 1  # the bounds of epsilon for k = 3


def test_between_anova_hand_worked_and_its_df_differ_from_the_within_one(hand: pd.DataFrame) -> None:
    res = between_anova(hand, "value", "treatment")
    assert (res["df1"], res["df2"]) == (2, 15)
    assert res["F"] == pytest.approx(39.0)
    assert res["p"] == pytest.approx(stats.f.sf(39.0, 2, 15))
    assert res["np2"] == pytest.approx(52 / 62)
    assert rm_anova(hand, "value", "treatment", "subject")["df2"] == 10


def test_18_participants_give_the_papers_f_2_51_between_and_f_2_34_within() -> None:
    rng = np.random.default_rng(3)
    data = long({t: list(rng.normal(m, 1.0, 18)) for t, m in (("teleop", 5), ("sag", 4), ("vosa", 4.2))})
    assert (between_anova(data, "value", "treatment")["df1"], between_anova(data, "value", "treatment")["df2"]) == (
        2, 51)
    assert rm_anova(data, "value", "treatment", "subject")["df2"] == 34


def test_two_levels_have_trivial_sphericity() -> None:
    res = rm_anova(long({"a": SLEEP_1, "b": SLEEP_2}), "value", "treatment", "subject")
    assert res["eps_gg"] == 1.0 and math.isnan(res["mauchly_W"]) and res["p_gg"] == res["p"]
    # With two levels the RM ANOVA is the paired t-test squared.
    assert res["F"] == pytest.approx(4.062128**2, rel=1e-6)


def test_too_few_participants_is_insufficient_data() -> None:
    with pytest.raises(InsufficientData):
        rm_anova(long({"a": [1.0], "b": [2.0]}), "value", "treatment", "subject")


def test_paired_ttest_matches_students_sleep_data() -> None:
    table = paired_ttests(long({"drug1": SLEEP_1, "drug2": SLEEP_2}), "value", "treatment", "subject",
                          ["drug1", "drug2"])
    row = table.iloc[0]
    assert (row["a"], row["b"], row["df"]) == ("drug1", "drug2", 9)
    assert row["t"] == pytest.approx(-4.0621, abs=1e-4)
    assert row["p"] == pytest.approx(0.002833, abs=1e-6)
    assert row["mean_diff"] == pytest.approx(-1.58)
    assert row["ci_low"] == pytest.approx(-2.4598858, abs=1e-6)
    assert row["ci_high"] == pytest.approx(-0.7001142, abs=1e-6)
    diffs = np.subtract(SLEEP_1, SLEEP_2)
    assert row["dz"] == pytest.approx(diffs.mean() / diffs.std(ddof=1))


def test_paired_ttests_hand_worked_with_holm_and_bonferroni(hand: pd.DataFrame) -> None:
    table = paired_ttests(hand, "value", "treatment", "subject", ["A", "B", "C"])
    assert [tuple(x) for x in table[["a", "b"]].to_numpy()] == [("A", "B"), ("A", "C"), ("B", "C")]
    ab = table.iloc[0]
    assert ab["t"] == pytest.approx(-math.sqrt(3)) and ab["df"] == 5
    assert ab["mean_diff"] == pytest.approx(-1.0)
    assert ab["dz"] == pytest.approx(-1 / math.sqrt(2))
    half = stats.t.ppf(0.975, 5) / math.sqrt(3)
    assert (ab["ci_low"], ab["ci_high"]) == (pytest.approx(-1 - half), pytest.approx(-1 + half))
    p = table["p"].to_numpy()
    assert table["p_bonferroni"].to_numpy() == pytest.approx(np.minimum(p * 3, 1))
    order = np.argsort(p)
    holm = np.maximum.accumulate(p[order] * np.array([3, 2, 1]))
    assert table["p_holm"].to_numpy()[order] == pytest.approx(np.minimum(holm, 1))


def test_friedman_hand_worked(hand: pd.DataFrame) -> None:
    res = friedman(hand, "value", "treatment", "subject")
    assert res["df"] == 2
    assert res["chi2"] == pytest.approx(9.75 / (138 / 144))
    assert res["p"] == pytest.approx(stats.chi2.sf(9.75 / (138 / 144), 2))
    assert res["W"] == pytest.approx(9.75 / (138 / 144) / 12)


def test_pairwise_wilcoxon_hand_worked(hand: pd.DataFrame) -> None:
    table = pairwise_wilcoxon(hand, "value", "treatment", "subject", ["A", "B", "C"])
    ab = table.iloc[0]
    assert (ab["a"], ab["b"], ab["W"]) == ("A", "B", 2.0)
    assert ab["rbc"] == pytest.approx(-11 / 15)
    assert (table["p_holm"] >= table["p"]).all()


def test_wilcoxon_of_identical_answers_is_no_difference() -> None:
    table = pairwise_wilcoxon(long({"a": [3, 4, 5], "b": [3, 4, 5]}), "value", "treatment", "subject")
    assert (table.iloc[0]["W"], table.iloc[0]["p"]) == (0.0, 1.0)


def test_noninferiority_lower_is_better_by_hand(hand: pd.DataFrame) -> None:
    alpha = 0.05
    res = noninferiority(hand, "value", "treatment", "subject", "A", "B", 20.0, lower_is_better=True, alpha=alpha)
    se = 1 / math.sqrt(3)
    margin = 0.2 * 3.0
    t = (-1.0 - margin) / se
    half = stats.t.ppf(1 - alpha, 5) * se
    assert res["margin"] == pytest.approx(margin)
    assert res["t"] == pytest.approx(t) and res["df"] == 5
    assert res["p"] == pytest.approx(stats.t.cdf(t, 5))
    assert (res["ci_low"], res["ci_high"]) == (pytest.approx(-1 - half), pytest.approx(-1 + half))
    assert res["noninferior"] is True
    # The smallest margin the data support: the upper CI bound, in units and in % of the reference mean.
    assert res["smallest_margin"] == pytest.approx(-1 + half)
    assert res["smallest_margin_pct"] == pytest.approx((-1 + half) / 3.0 * 100)
    assert res["mean_diff_pct"] == pytest.approx(-100 / 3)


def test_noninferiority_higher_is_better_puts_the_margin_on_the_other_side(hand: pd.DataFrame) -> None:
    # A is 1 lower than B: good when lower is better, bad when higher is better.
    res = noninferiority(hand, "value", "treatment", "subject", "A", "B", 20.0, lower_is_better=False)
    se = 1 / math.sqrt(3)
    t = (-1.0 + 0.6) / se
    assert res["t"] == pytest.approx(t)
    assert res["p"] == pytest.approx(stats.t.sf(t, 5))
    assert res["noninferior"] is False
    half = stats.t.ppf(0.95, 5) * se
    assert res["smallest_margin"] == pytest.approx(1 + half)  # -ci_low: the bound on the worse side
    assert res["smallest_margin"] > res["margin"]


def test_noninferiority_decision_agrees_with_the_ci_bound() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        ref = rng.normal(80, 10, 18)
        data = long({"vosa": list(ref + rng.normal(rng.uniform(-10, 15), 8, 18)), "sag": list(ref)})
        for lower in (True, False):
            res = noninferiority(data, "value", "treatment", "subject", "vosa", "sag", 10.0, lower, 0.05)
            bound_ok = res["ci_high"] < res["margin"] if lower else res["ci_low"] > -res["margin"]
            assert res["noninferior"] == bound_ok


def test_noninferiority_needs_a_positive_reference_mean() -> None:
    data = long({"vosa": [-1.0, -2.0, -3.0], "sag": [-1.0, -2.0, -2.5]})
    with pytest.raises(InsufficientData, match="mean of sag"):
        noninferiority(data, "value", "treatment", "subject", "vosa", "sag", 10.0, True)


def test_complete_cases_names_who_and_why() -> None:
    data = long(HAND)
    data.loc[(data["subject"] == "S2") & (data["treatment"] == "C"), "value"] = np.nan
    data = data[~((data["subject"] == "S4") & (data["treatment"].isin(["A", "B"])))]
    complete, dropped = complete_cases(data, "value", "treatment", "subject", ["A", "B", "C"])
    assert dropped == [("S2", "no value for C"), ("S4", "no value for A, B")]
    assert sorted(set(complete["subject"])) == ["S0", "S1", "S3", "S5"]


def test_rm_anova_with_too_few_subjects_for_mauchly_matches_the_sums_of_squares(hand: pd.DataFrame) -> None:
    from analysis.parametric import _rm_anova_without_mauchly

    two = hand[hand["subject"].isin(["S0", "S1"])]
    res = rm_anova(two, "value", "treatment", "subject")  # pingouin's Mauchly divides by zero at n = 2, k = 3
    assert (res["df1"], res["df2"]) == (2, 2) and math.isnan(res["mauchly_p"])
    # The fallback's own arithmetic agrees with pingouin where pingouin can run.
    wide = hand.pivot(index="subject", columns="treatment", values="value")
    full = _rm_anova_without_mauchly(wide)
    assert full["F"] == pytest.approx(780 / 22) and full["np2"] == pytest.approx(156 / 178)
    assert full["eps_gg"] == pytest.approx(rm_anova(hand, "value", "treatment", "subject")["eps_gg"])


def test_wilcoxon_method_is_exact_only_without_ties_or_zeros() -> None:
    """Likert differences always tie: those get the normal approximation (R's rule), never scipy's slow
    permutation test; distinct non-zero differences get the exact distribution."""
    import numpy as np
    import scipy.stats

    from analysis.pairwise import pairwise_wilcoxon, wilcoxon_method

    assert wilcoxon_method(np.array([1.0, -2.0, 3.5, 4.0])) == "exact"
    assert wilcoxon_method(np.array([1.0, -1.0, 2.0])) == "approx"  # tied absolute values
    assert wilcoxon_method(np.array([0.0, 1.0, 2.0])) == "approx"  # a zero difference
    assert wilcoxon_method(np.arange(1.0, 60.0)) == "approx"  # past the exact table's size

    x = np.array([3, 4, 5, 5, 6, 2, 3, 4, 5, 6, 7, 1.0])
    y = np.array([2, 4, 4, 6, 5, 2, 2, 3, 4, 4, 5, 2.0])
    import pandas as pd

    long = pd.DataFrame(
        {
            "subject": list(range(12)) * 2,
            "treatment": ["a"] * 12 + ["b"] * 12,
            "rating": np.concatenate([x, y]),
        }
    )
    row = pairwise_wilcoxon(long, "rating", "treatment", "subject").iloc[0]
    expected = scipy.stats.wilcoxon(x, y, method="approx", correction=True).pvalue
    assert row["p"] == pytest.approx(expected, rel=1e-12)


def test_rm_anova_of_constant_data_is_nan_not_an_exception() -> None:
    """Every attempt ending alike (a pilot whose operator fails every attempt at the time limit) gives
    identical values: the ANOVA is undefined (0 / 0), reported as NaN, never a ZeroDivisionError."""
    from analysis.parametric import rm_anova

    long = pd.DataFrame(
        {"subject": [1, 1, 1, 2, 2, 2], "treatment": ["a", "b", "c"] * 2, "time_s": [240.0] * 6}
    )
    result = rm_anova(long, "time_s", "treatment", "subject")
    assert math.isnan(result["F"]) and math.isnan(result["p"]) and math.isnan(result["np2"])
    assert result["df1"] == 2 and result["df2"] == 2


@pytest.mark.parametrize("subjects", [2, 5])
def test_rm_anova_without_residual_variance_is_not_computable(subjects: int) -> None:
    """Every participant differing between the treatments by the same amounts (two participants answering an
    item alike) leaves no residual: F is 0 / 0 or infinite, and the subtraction can give SS_error = -1e-16 and
    a negative F (a 2-participant pilot printed F(2, 2) = -3e15). Reported as NaN, in the report's path (2
    subjects: the sums of squares; 5: pingouin) and in power's vectorised one alike."""
    from analysis import vectorised

    values = np.array([[1.0 + 0.7 * i + 0.3 * j + 0.1 for j in range(3)] for i in range(subjects)])
    long = pd.DataFrame({"subject": np.repeat(np.arange(subjects), 3), "treatment": ["a", "b", "c"] * subjects,
                         "y": values.ravel()})
    result = rm_anova(long, "y", "treatment", "subject")
    assert math.isnan(result["F"]) and math.isnan(result["p"]) and math.isnan(result["p_gg"])
    batch = vectorised.rm_anova(values[None], np.ones((1, subjects), dtype=bool))
    assert np.isnan(batch.F[0]) and np.isnan(batch.p[0]) and np.isnan(batch.p_gg[0])
    # A hair of residual variance is a test again.
    values[0, 0] += 0.05
    long["y"] = values.ravel()
    assert rm_anova(long, "y", "treatment", "subject")["F"] > 0
