"""Parametric omnibus tests on tidy (long) data: repeated-measures and between-subjects one-way ANOVA.

Functions take a long DataFrame plus column names, as pingouin's do (``data, dv, within, subject``), and
return a dict of named statistics. The arithmetic is pingouin's (0.7.0, pinned in pyproject.toml because
the column names ``ddof1``, ``p_unc``, ``p_GG_corr``, ``W_spher``... are relied on); what is ours is the
composition, complete-case handling and the names of the results.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pingouin as pg
from scipy import stats


class InsufficientData(ValueError):
    """A test cannot be computed on these data (too few participants or levels); the message says why."""


def complete_cases(
    data: pd.DataFrame, dv: str, within: str, subject: str, levels: list[str] | None = None
) -> tuple[pd.DataFrame, list[tuple[str, str]]]:
    """Keep only the subjects with a value at every level of ``within`` (listwise deletion).

    levels: the levels every subject must have (default: every level in ``data``). Returns the long table of
    the complete subjects (columns subject, within, dv) and the dropped subjects as ``(subject, reason)``,
    e.g. ``("P03", "no value for vosa")``, sorted by subject.
    """
    levels = list(dict.fromkeys(data[within])) if levels is None else list(levels)
    present = data[data[dv].notna() & data[within].isin(levels)]
    wide = present.pivot(index=subject, columns=within, values=dv)
    wide = wide.reindex(index=sorted(pd.unique(data[subject])), columns=levels)
    missing = wide.isna()
    dropped = [
        (str(s), "no value for " + ", ".join(str(lv) for lv, gone in zip(levels, row, strict=True) if gone))
        for s, row in zip(wide.index, missing.to_numpy(), strict=True)
        if row.any()
    ]
    keep = wide.index[~missing.any(axis=1)]
    long = present[present[subject].isin(keep)][[subject, within, dv]].reset_index(drop=True)
    return long, dropped


def _wide(data: pd.DataFrame, dv: str, within: str, subject: str) -> pd.DataFrame:
    return data.pivot(index=subject, columns=within, values=dv).dropna()


def rm_anova(data: pd.DataFrame, dv: str, within: str, subject: str) -> dict[str, float]:
    """Single-factor repeated-measures ANOVA, with Mauchly's test and the Greenhouse-Geisser correction.

    F = MS_effect / MS_error with df1 = k - 1 and df2 = (k - 1)(n - 1) for k levels and n subjects
    (18 participants x 3 treatments: F(2, 34)). np2 = SS_effect / (SS_effect + SS_error) (partial eta
    squared); ng2 = SS_effect / (SS_effect + SS_subjects + SS_error) (generalised, Olejnik & Algina 2003,
    equal to eta squared in a one-way design). mauchly_W, mauchly_p: Mauchly's test of sphericity (NaN when
    k = 2, where sphericity holds trivially, or with too few subjects for the test); eps_gg: the
    Greenhouse-Geisser epsilon (1 for k = 2); p_gg: the p of F on (eps df1, eps df2). Subjects lacking a
    level are dropped (use ``complete_cases`` first to know who). Raises ``InsufficientData`` with fewer
    than 2 complete subjects or 2 levels.

    Example (pingouin's documented one: ``pg.read_dataset("rm_anova_wide")``, 9 complete subjects, 4 levels):
    F(3, 24) = 5.2007, p = .0066, ng2 = 0.3464, eps = 0.6943, W = 0.3068, p_spher = 0.1634, p_gg = 0.0167.
    """
    wide = _wide(data, dv, within, subject)
    n, k = wide.shape
    if k < 2:
        raise InsufficientData(f"needs at least 2 levels of {within}, found {k}")
    if n < 2:
        raise InsufficientData(f"needs at least 2 participants with every level, found {n}")
    long = wide.reset_index().melt(id_vars=subject, var_name=within, value_name=dv)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        # pingouin 0.7.0 calls pandas APIs that pandas 3 deprecates; not ours to fix.
        warnings.filterwarnings("ignore", module="pingouin")
        try:
            aov = pg.rm_anova(data=long, dv=dv, within=within, subject=subject, correction=True, detailed=True,
                              effsize="ng2")
        except (ZeroDivisionError, np.linalg.LinAlgError):
            # Too few subjects for Mauchly's chi-square, which pingouin always computes (it divides by zero);
            # the ANOVA itself is still defined.
            return _rm_anova_without_mauchly(wide)
    effect, error = aov.iloc[0], aov.iloc[1]
    ss_effect, ss_error = float(effect.get("SS", np.nan)), float(error.get("SS", np.nan))
    with np.errstate(all="ignore"):
        np2 = ss_effect / (ss_effect + ss_error) if ss_effect + ss_error > 0 else float("nan")
    spherical_trivially = k == 2
    degenerate = _no_residual(ss_error, wide)
    return {
        "n": int(n),
        "F": float("nan") if degenerate else float(effect.get("F", np.nan)),
        "df1": float(effect.get("DF", np.nan)),
        "df2": float(error.get("DF", np.nan)),
        "p": float("nan") if degenerate else float(effect.get("p_unc", np.nan)),
        "np2": float(np2),
        "ng2": float(effect.get("ng2", np.nan)),
        "mauchly_W": float("nan") if spherical_trivially else float(effect.get("W_spher", np.nan)),
        "mauchly_p": float("nan") if spherical_trivially else float(effect.get("p_spher", np.nan)),
        "eps_gg": 1.0 if spherical_trivially else float(effect.get("eps", np.nan)),
        "p_gg": float("nan") if degenerate else float(effect.get("p_unc" if spherical_trivially else "p_GG_corr",
                                                                     np.nan)),
    }


def _no_residual(ss_error: float, wide: pd.DataFrame) -> bool:
    """Whether the residual sum of squares is zero up to rounding: every participant differs between the
    treatments by the same amounts (two participants answering a Likert item alike, say). F is then 0 / 0 or
    infinite, and the subtraction that gives SS_error can even leave it a hair below zero (a negative F), so
    F and p are reported as not computable rather than as a test."""
    y = wide.to_numpy(float)
    ss_total = float(((y - y.mean()) ** 2).sum())
    return bool(ss_error <= 1e-10 * ss_total) if ss_total > 0 else True


def _rm_anova_without_mauchly(wide: pd.DataFrame) -> dict[str, float]:
    """The one-way repeated-measures ANOVA from its sums of squares (wide: subjects x levels), for the
    few-subject case where pingouin cannot run: SS_effect = n sum_j (mean_j - mean)^2, SS_subjects = k sum_i
    (mean_i - mean)^2, SS_error = SS_total - SS_effect - SS_subjects. Epsilon from pingouin."""
    y = wide.to_numpy(float)
    n, k = y.shape
    grand = y.mean()
    # numpy scalars, not floats: constant data (every attempt failed alike) give 0 / 0, which must be NaN
    # ("cannot be computed" in the report), not a ZeroDivisionError.
    ss_effect = n * np.float64(((y.mean(axis=0) - grand) ** 2).sum())
    ss_subjects = k * np.float64(((y.mean(axis=1) - grand) ** 2).sum())
    ss_error = np.float64(((y - grand) ** 2).sum()) - ss_effect - ss_subjects
    df1, df2 = k - 1, (k - 1) * (n - 1)
    with np.errstate(all="ignore"):
        f_value = np.float64("nan") if _no_residual(float(ss_error), wide) else (ss_effect / df1) / (ss_error / df2)
        eps = float(pg.epsilon(wide, correction="gg"))
        np2 = float(ss_effect / (ss_effect + ss_error))
        ng2 = float(ss_effect / (ss_effect + ss_subjects + ss_error))
    return {
        "n": int(n), "F": float(f_value), "df1": float(df1), "df2": float(df2),
        "p": float(stats.f.sf(f_value, df1, df2)),
        "np2": np2, "ng2": ng2,
        "mauchly_W": float("nan"), "mauchly_p": float("nan"), "eps_gg": eps,
        "p_gg": float(stats.f.sf(f_value, eps * df1, eps * df2)),
    }


def between_anova(data: pd.DataFrame, dv: str, between: str) -> dict[str, float]:
    """One-way between-subjects ANOVA on every observation: the paper's method, which treats the 3 x 18
    observations as 54 independent ones and so reports F(2, 51) where the design calls for F(2, 34).

    F = MS_between / MS_within with df1 = k - 1, df2 = N - k for N observations; np2 = SS_between /
    SS_total. Rows with a missing ``dv`` are left out. Raises ``InsufficientData`` with fewer than 2 groups
    or no residual degrees of freedom.
    """
    rows = data[data[dv].notna()]
    k = rows[between].nunique()
    if k < 2 or len(rows) <= k:
        raise InsufficientData(f"needs at least 2 groups and more observations than groups, found {k} and {len(rows)}")
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.filterwarnings("ignore", module="pingouin")
        aov = pg.anova(data=rows, dv=dv, between=between, detailed=True)
    effect, error = aov.iloc[0], aov.iloc[1]
    return {
        "n_obs": len(rows),
        "F": float(effect.get("F", np.nan)),
        "df1": float(effect.get("DF", np.nan)),
        "df2": float(error.get("DF", np.nan)),
        "p": float(effect.get("p_unc", np.nan)),
        "np2": float(effect.get("np2", np.nan)),
    }
