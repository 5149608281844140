"""Pairwise comparisons between the levels of a within-subject factor, on tidy (long) data.

``paired_ttests``: post-hoc paired two-tailed t-tests (the paper's), with Holm and Bonferroni beside the
uncorrected p. ``pairwise_wilcoxon``: Wilcoxon signed-rank tests for ordinal items (Likert), Holm-corrected.
Every difference is ``a - b`` for the pair (a, b), with pairs in the order of ``levels``.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pandas as pd
import pingouin as pg
from scipy import stats

from analysis.parametric import InsufficientData

POSTHOC_COLUMNS: tuple[str, ...] = (
    "a", "b", "n", "t", "df", "p", "p_holm", "p_bonferroni", "mean_diff", "ci_low", "ci_high", "dz",
)
WILCOXON_COLUMNS: tuple[str, ...] = ("a", "b", "n", "W", "p", "p_holm", "rbc")


def _wide(data: pd.DataFrame, dv: str, within: str, subject: str, levels: list[str] | None) -> pd.DataFrame:
    wide = data.pivot(index=subject, columns=within, values=dv)
    if levels is not None:
        wide = wide.reindex(columns=levels)
    wide = wide.dropna()
    if wide.shape[1] < 2:
        raise InsufficientData(f"needs at least 2 levels of {within}, found {wide.shape[1]}")
    if wide.shape[0] < 2:
        raise InsufficientData(f"needs at least 2 participants with every level, found {wide.shape[0]}")
    return wide


def _adjust(p: np.ndarray, method: str) -> np.ndarray:
    """Holm or Bonferroni over the finite p values (a NaN p stays NaN and is not counted)."""
    out = np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = pg.multicomp(p[ok], method=method)[1]
    return out


def paired_ttests(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    levels: list[str] | None = None,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """Paired two-tailed t-test for every pair of levels (complete subjects only).

    For the pair (a, b), d_i = a_i - b_i over the n subjects: t = mean(d) / (sd(d) / sqrt(n)), df = n - 1,
    p two-tailed; mean_diff = mean(d) with its ``confidence`` CI (ci_low, ci_high); Cohen's d_z = mean(d) /
    sd(d) (Lakens 2013; pingouin's own paired ``cohen_d`` is d_av, which is why d_z is computed here).
    p_holm, p_bonferroni: adjusted over the pairs of this call. Columns: ``POSTHOC_COLUMNS``.

    Example (Student's sleep data, drug 2 minus drug 1, 10 subjects): t(9) = 4.062, p = .00283,
    mean_diff = 1.58 h, 95 % CI [0.700, 2.460], d_z = 1.285.
    """
    wide = _wide(data, dv, within, subject, levels)
    rows = []
    for a, b in itertools.combinations(list(wide.columns), 2):
        x, y = wide[a].to_numpy(float), wide[b].to_numpy(float)
        d = x - y
        sd = float(np.std(d, ddof=1))
        if sd == 0.0:
            # Identical differences: t is undefined (0/0) or infinite; say so plainly rather than warn.
            mean = float(d.mean())
            t, p, ci = (float("nan"), float("nan"), (mean, mean)) if mean == 0 else (
                float(np.sign(mean)) * float("inf"), 0.0, (mean, mean))
        else:
            # scipy's paired test: same t and p as pingouin's, and an unrounded CI (pingouin rounds it to
            # two decimals, too coarse for Likert differences).
            res = stats.ttest_rel(x, y)
            t, p = float(res.statistic), float(res.pvalue)
            interval = res.confidence_interval(confidence_level=confidence)
            ci = (float(interval.low), float(interval.high))
        rows.append({
            "a": a, "b": b, "n": len(d), "t": t, "df": float(len(d) - 1), "p": p,
            "mean_diff": float(d.mean()), "ci_low": float(ci[0]), "ci_high": float(ci[1]),
            "dz": float(d.mean() / sd) if sd > 0 else float("nan"),
        })
    table = pd.DataFrame(rows)
    table["p_holm"] = _adjust(table["p"].to_numpy(float), "holm")
    table["p_bonferroni"] = _adjust(table["p"].to_numpy(float), "bonf")
    return table[list(POSTHOC_COLUMNS)]


EXACT_WILCOXON_MAX_N = 50


def wilcoxon_method(differences: np.ndarray) -> str:
    """scipy's ``method`` for a signed-rank test of paired ``differences``: "exact" for at most
    ``EXACT_WILCOXON_MAX_N`` non-zero differences with no ties among their absolute values, else "approx".

    Said explicitly because scipy's own "auto" turns to a permutation test for small samples with ties or
    zeros, which is what Likert ratings always have: 2^n sign flips, about a second a pair at n = 12, a
    different p than the docstring promised, and minutes for one study's analysis.
    """
    d = np.asarray(differences, dtype=float)
    nonzero = np.abs(d[d != 0])
    exact = len(nonzero) == len(d) and len(nonzero) <= EXACT_WILCOXON_MAX_N and len(np.unique(nonzero)) == len(nonzero)
    return "exact" if exact else "approx"


def pairwise_wilcoxon(
    data: pd.DataFrame, dv: str, within: str, subject: str, levels: list[str] | None = None
) -> pd.DataFrame:
    """Wilcoxon signed-rank test for every pair of levels (complete subjects only), Holm-adjusted.

    W: the smaller of the signed-rank sums (scipy's statistic, zero differences dropped, ``wilcox``); p
    two-sided, by ``wilcoxon_method``: exact for n <= 50 without ties or zeros, else the normal approximation
    with tie and continuity corrections (R's ``wilcox.test`` rule); rbc: the
    matched-pairs rank-biserial correlation, positive when a tends to exceed b. A pair whose differences are
    all zero gets W = 0, p = 1 (no evidence of a difference). Columns: ``WILCOXON_COLUMNS``.
    """
    wide = _wide(data, dv, within, subject, levels)
    rows = []
    for a, b in itertools.combinations(list(wide.columns), 2):
        x, y = wide[a].to_numpy(float), wide[b].to_numpy(float)
        if np.all(x == y):
            rows.append({"a": a, "b": b, "n": len(x), "W": 0.0, "p": 1.0, "rbc": 0.0})
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.filterwarnings("ignore", module="pingouin")
            res = pg.wilcoxon(x, y, method=wilcoxon_method(x - y)).iloc[0]
        rows.append({"a": a, "b": b, "n": len(x), "W": float(res["W_val"]), "p": float(res["p_val"]),
                     "rbc": float(res["RBC"])})
    table = pd.DataFrame(rows)
    table["p_holm"] = _adjust(table["p"].to_numpy(float), "holm")
    return table[list(WILCOXON_COLUMNS)]
