"""The report's tests, computed for many resamples at once (numpy, one row per resample).

Every function takes the resampled values ``y`` of shape (R, N, ...) (R resamples of N participants) and a
mask ``w`` of shape (R, N): True where the drawn participant is a complete case of the test (has a value
under every treatment the test uses). Masked-out participants are ignored, exactly as the report's
complete-case analysis drops them, so the participants counted, n, may differ between resamples.

Each function returns the statistics the report's verdict reads, as arrays of shape (R,), with the same
arithmetic and the same conventions as the per-resample code it stands for (``tests/analysis/
test_power_vectorised.py`` checks them equal on samples of resamples):

- ``rm_anova``: ``analysis.parametric.rm_anova`` (pingouin's single-factor repeated-measures ANOVA, Mauchly's
  test as R's ``mauchly.test`` and pingouin compute it, the Greenhouse-Geisser epsilon and corrected p);
- ``paired_t``: ``analysis.pairwise.paired_ttests`` (scipy's paired two-tailed t; identical differences give
  p = 0, or NaN when they are all zero) and ``adjust`` its Holm and Bonferroni p;
- ``noninferiority``: ``analysis.equivalence.noninferiority`` (one-sided paired t against a margin in percent
  of the reference's mean).

A statistic that the report could not compute (fewer than 2 participants, a reference mean that is not
positive) is NaN here, and a NaN p never rejects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, stats


@dataclass(frozen=True)
class RmAnova:
    """Per resample: n participants, F, p, Greenhouse-Geisser epsilon, Mauchly's p (NaN with 2 levels, where
    sphericity holds trivially) and the Greenhouse-Geisser corrected p."""

    n: np.ndarray
    F: np.ndarray
    p: np.ndarray
    eps_gg: np.ndarray
    mauchly_p: np.ndarray
    p_gg: np.ndarray

    def gate(self, alpha: float) -> np.ndarray:
        """The p that gates the post-hoc tests (``Entry.omnibus_p`` for "rm"): the corrected p where Mauchly's
        test rejects sphericity at alpha, the plain p elsewhere."""
        return np.where(self.mauchly_p < alpha, self.p_gg, self.p)


@dataclass(frozen=True)
class PairedT:
    """Per resample: n, t, two-sided p and the mean difference a - b."""

    n: np.ndarray
    t: np.ndarray
    p: np.ndarray
    mean_diff: np.ndarray


def _weighted_mean(x: np.ndarray, w: np.ndarray, n: np.ndarray) -> np.ndarray:
    mean: np.ndarray = np.where(w, x, 0.0).sum(axis=1) / n
    return mean


def rm_anova(y: np.ndarray, w: np.ndarray) -> RmAnova:
    """One-way repeated-measures ANOVA of ``y`` (R, N, k: k treatments) over the participants where ``w``.

    SS_effect = n sum_j (mean_j - grand)^2, SS_subjects = k sum_i (mean_i - grand)^2, SS_error = SS_total -
    SS_effect - SS_subjects; F on (k - 1, (k - 1)(n - 1)). Mauchly's W = det(M) / (tr(M) / d)^d for the
    covariance M of the d = k - 1 orthonormal contrasts, chi-square = -(n - 1) f log W with f = 1 - (2d^2 + d +
    2) / (6 d (n - 1)) and R's second-order term; epsilon = tr(M)^2 / (d tr(M^2)), at most 1; the corrected
    p is F's on (max(eps df1, 1), max(eps df2, 1)).
    """
    r, _, k = y.shape
    wf = w.astype(float)
    n = wf.sum(axis=1)
    y0 = np.where(w[..., None], y, 0.0)
    with np.errstate(all="ignore"):
        col = y0.sum(axis=1) / n[:, None]
        grand = col.mean(axis=1)
        ss_effect = n * ((col - grand[:, None]) ** 2).sum(axis=1)
        ss_subjects = k * (wf * (y0.mean(axis=2) - grand[:, None]) ** 2).sum(axis=1)
        ss_total = (wf[..., None] * (y0 - grand[:, None, None]) ** 2).sum(axis=(1, 2))
        ss_error = ss_total - ss_effect - ss_subjects
        df1, df2 = k - 1.0, (k - 1.0) * (n - 1.0)
        # No residual up to rounding (every participant differs between treatments by the same amounts): F is
        # not computable, as in analysis.parametric.rm_anova (the subtraction can leave SS_error just below 0).
        no_residual = ~(ss_error > 1e-10 * ss_total)
        f_value = np.where(no_residual, np.nan, (ss_effect / df1) / (ss_error / df2))
        p = np.where(n >= 2, stats.f.sf(f_value, df1, df2), np.nan)
        if k == 2:
            nan = np.full(r, np.nan)
            return RmAnova(n=n, F=f_value, p=p, eps_gg=np.ones(r), mauchly_p=nan, p_gg=p)
        centred = (y0 - col[:, None, :]) * wf[..., None]
        cov = np.einsum("rni,rnj->rij", centred, centred) / (n - 1.0)[:, None, None]
        contrasts = linalg.helmert(k)  # (d, k), orthonormal rows orthogonal to the constant
        m = contrasts @ cov @ contrasts.T
        d = k - 1
        trace = np.trace(m, axis1=1, axis2=2)
        trace_sq = np.trace(m @ m, axis1=1, axis2=2)
        eps = np.minimum(trace**2 / (d * trace_sq), 1.0)
        mauchly_p = _mauchly_p(m, n - 1.0, k)
        p_gg = stats.f.sf(f_value, np.maximum(df1 * eps, 1.0), np.maximum(df2 * eps, 1.0))
    enough = n >= 2  # the report's InsufficientData: no ANOVA, so no gate
    p, p_gg = np.where(enough, p, np.nan), np.where(enough, p_gg, np.nan)
    return RmAnova(n=n, F=f_value, p=p, eps_gg=eps, mauchly_p=mauchly_p, p_gg=p_gg)


def _mauchly_p(m: np.ndarray, df_resid: np.ndarray, k: int) -> np.ndarray:
    """Mauchly's p from the contrasts' covariance ``m`` (R, d, d), as pingouin 0.7.0's ``_mauchly``: a
    singular ``m`` gives W = 0 and p = 0; too few participants for the chi-square (f = 0) give NaN."""
    d = m.shape[1]
    finite = np.isfinite(m).all(axis=(1, 2))
    sign, logdet = np.linalg.slogdet(np.where(finite[:, None, None], m, np.eye(d)))
    log_w = np.where(sign > 0, logdet - d * np.log(np.trace(m, axis1=1, axis2=2) / d), -np.inf)
    ddof = d * (d + 1) / 2.0 - 1.0
    f = 1.0 - (2 * d**2 + d + 2) / (6.0 * d * df_resid)
    w2 = (d + 2) * (d - 1) * (d - 2) * (2 * d**3 + 6 * d**2 + 3 * k + 2) / (288.0 * (df_resid * d * f) ** 2)
    chi_sq = -df_resid * f * log_w
    p1, p2 = stats.chi2.sf(chi_sq, ddof), stats.chi2.sf(chi_sq, ddof + 4)
    p = p1 + w2 * (p2 - p1)
    # pingouin divides by f (Python floats): with f = 0 the report falls back to "no Mauchly test".
    return np.where(finite & (f != 0.0), p, np.nan)


def paired_t(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> PairedT:
    """Paired two-tailed t-test of a - b (each (R, N)) over the participants where ``w``: t = mean(d) /
    (sd(d) / sqrt(n)) on n - 1 degrees of freedom. Identical differences (sd = 0): t = +-inf and p = 0, or
    NaN when every difference is zero."""
    wf = w.astype(float)
    n = wf.sum(axis=1)
    d = a - b
    with np.errstate(all="ignore"):
        mean = _weighted_mean(d, w, n)
        sd = np.sqrt((wf * np.where(w, d - mean[:, None], 0.0) ** 2).sum(axis=1) / (n - 1.0))
        t = mean / (sd / np.sqrt(n))
        p = 2.0 * stats.t.sf(np.abs(t), n - 1.0)
    constant = sd == 0.0
    with np.errstate(invalid="ignore"):
        t = np.where(constant, np.where(mean == 0.0, np.nan, np.sign(mean) * np.inf), t)
    p = np.where(constant, np.where(mean == 0.0, np.nan, 0.0), p)
    p = np.where(n >= 2, p, np.nan)
    return PairedT(n=n, t=t, p=p, mean_diff=mean)


def adjust(p: np.ndarray, method: str) -> np.ndarray:
    """Holm ("holm") or Bonferroni ("bonferroni") adjustment of ``p`` (R, m: m tests per resample) over
    each row's finite p values, as ``pingouin.multicomp``; NaN stays NaN and is not counted."""
    finite = np.isfinite(p)
    m = finite.sum(axis=1, keepdims=True).astype(float)
    if method == "bonferroni":
        return np.where(finite, np.minimum(p * m, 1.0), np.nan)
    order = np.argsort(np.where(finite, p, np.inf), axis=1, kind="stable")
    ranked = np.take_along_axis(p, order, axis=1)
    factors = m - np.arange(p.shape[1])[None, :]
    steps = np.minimum(np.maximum.accumulate(np.where(np.isfinite(ranked), factors * ranked, -np.inf), axis=1), 1.0)
    out = np.empty_like(p)
    np.put_along_axis(out, order, steps, axis=1)
    return np.where(finite, out, np.nan)


def noninferiority(
    treatment: np.ndarray, reference: np.ndarray, w: np.ndarray, margin_pct: float, lower_is_better: bool,
) -> np.ndarray:
    """The one-sided p of the non-inferiority test of ``treatment`` against ``reference`` (each (R, N)), per
    resample: d = treatment - reference, margin M = margin_pct / 100 x mean(reference); lower is better:
    t = (mean(d) - M) / se, p = P(T <= t); higher: t = (mean(d) + M) / se, p = P(T >= t), T on n - 1 degrees
    of freedom. Identical differences decide with certainty (p = 0 or 1). NaN with fewer than 2
    participants or a reference mean that is not positive."""
    wf = w.astype(float)
    n = wf.sum(axis=1)
    d = treatment - reference
    with np.errstate(all="ignore"):
        ref_mean = _weighted_mean(reference, w, n)
        shift = margin_pct / 100.0 * ref_mean * (1.0 if lower_is_better else -1.0)
        mean = _weighted_mean(d, w, n)
        sd = np.sqrt((wf * np.where(w, d - mean[:, None], 0.0) ** 2).sum(axis=1) / (n - 1.0))
        t = (mean - shift) / (sd / np.sqrt(n))
        p = stats.t.cdf(t, n - 1.0) if lower_is_better else stats.t.sf(t, n - 1.0)
    better = mean < shift if lower_is_better else mean > shift
    p = np.where(sd == 0.0, np.where(better, 0.0, 1.0), p)
    return np.where((n >= 2) & (ref_mean > 0), p, np.nan)
