"""Non-inferiority of one treatment against a reference (Lesaffre 2008), paired, on tidy (long) data."""

from __future__ import annotations

from typing import Literal, TypedDict

import numpy as np
import pandas as pd
from scipy import stats

from analysis.parametric import InsufficientData


class NonInferiority(TypedDict):
    """``noninferiority``'s result: means, differences, margins and the CI in the measure's units, the
    percentages of the reference mean, ``df`` = n - 1, ``p`` one-sided."""

    treatment: str
    reference: str
    n: int
    direction: str
    alpha: float
    reference_mean: float
    mean_diff: float
    mean_diff_pct: float
    margin_pct: float
    margin: float
    t: float
    df: float
    p: float
    ci_low: float
    ci_high: float
    noninferior: bool
    smallest_margin: float
    smallest_margin_pct: float


def noninferiority(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    treatment: str,
    reference: str,
    margin_pct: float,
    lower_is_better: bool,
    alpha: float = 0.05,
) -> NonInferiority:
    """Is ``treatment`` no worse than ``reference`` by more than a margin? One-sided paired t-test.

    d_i = treatment_i - reference_i over the complete subjects; the margin M = margin_pct / 100 x
    mean(reference), in the measure's units. Lower is better (time, input, frustration): H0 mean(d) >= M
    against H1 mean(d) < M, t = (mean(d) - M) / (sd(d) / sqrt(n)), p = P(T_{n-1} <= t). Higher is better:
    H0 mean(d) <= -M against H1 mean(d) > -M, t = (mean(d) + M) / se, p = P(T_{n-1} >= t).
    ci_low, ci_high: the two-sided (1 - 2 alpha) CI of mean(d), whose relevant bound is the one-sided test:
    noninferior (p < alpha) exactly when ci_high < M (lower is better) or ci_low > -M (higher is better).
    smallest_margin: the smallest margin the data support, that bound (ci_high, or -ci_low), in units and as
    smallest_margin_pct of the reference mean (the paper's "within a 10.5 % (8.27 s) margin of SAG"); a
    negative value means the bound itself lies on the better side of zero.

    Raises ``InsufficientData`` with fewer than 2 complete subjects, or a reference mean that is not
    positive (a percentage margin is then meaningless).
    """
    wide = data.pivot(index=subject, columns=within, values=dv)
    if treatment not in wide.columns or reference not in wide.columns:
        missing = treatment if treatment not in wide.columns else reference
        raise InsufficientData(f"the data have no {missing!r}")
    wide = wide[[treatment, reference]].dropna()
    n = len(wide)
    if n < 2:
        raise InsufficientData(f"needs at least 2 participants with both {treatment} and {reference}, found {n}")
    x, r = wide[treatment].to_numpy(float), wide[reference].to_numpy(float)
    d = x - r
    ref_mean = float(r.mean())
    if not ref_mean > 0:
        raise InsufficientData(f"the mean of {reference} is {ref_mean:g}; a margin in percent of it is undefined")
    margin = margin_pct / 100.0 * ref_mean
    shift = margin if lower_is_better else -margin
    alternative: Literal["less", "greater"] = "less" if lower_is_better else "greater"
    sd = float(np.std(d, ddof=1))
    if sd == 0.0:
        # Every participant differs by the same amount: the bound is that amount, the decision certain.
        mean = float(d.mean())
        t = float(np.sign(mean - shift)) * float("inf") if mean != shift else float("nan")
        better = (mean < shift) if lower_is_better else (mean > shift)
        p = 0.0 if better else 1.0
        ci = (mean, mean)
    else:
        # scipy rather than pingouin: pingouin rounds its CI to two decimals.
        test = stats.ttest_1samp(d, popmean=shift, alternative=alternative)
        t, p = float(test.statistic), float(test.pvalue)
        interval = stats.ttest_rel(x, r).confidence_interval(confidence_level=1.0 - 2.0 * alpha)
        ci = (float(interval.low), float(interval.high))
    ci_low, ci_high = float(ci[0]), float(ci[1])
    smallest = ci_high if lower_is_better else -ci_low
    return {
        "treatment": treatment,
        "reference": reference,
        "n": int(n),
        "direction": "lower is better" if lower_is_better else "higher is better",
        "alpha": float(alpha),
        "reference_mean": ref_mean,
        "mean_diff": float(d.mean()),
        "mean_diff_pct": float(d.mean() / ref_mean * 100.0),
        "margin_pct": float(margin_pct),
        "margin": float(margin),
        "t": t,
        "df": float(n - 1),
        "p": p,
        "ci_low": ci_low,
        "ci_high": ci_high,
        "noninferior": bool(p < alpha),
        "smallest_margin": float(smallest),
        "smallest_margin_pct": float(smallest / ref_mean * 100.0),
    }
