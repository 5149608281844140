"""The vectorised tests (``analysis.vectorised``) equal the report's per-resample ones (pingouin, scipy) on
samples of resamples: with repeated participants, with participants masked out as incomplete, with 2, 3
and 4 treatments, and on the degenerate cases (identical differences, too few participants)."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from analysis import vectorised
from analysis.equivalence import noninferiority
from analysis.pairwise import paired_ttests
from analysis.parametric import InsufficientData, rm_anova

RTOL = 1e-9


def _long(y: np.ndarray, keep: np.ndarray, levels: list[str]) -> pd.DataFrame:
    """One resample (N x k values) as the report's long table, each draw its own participant."""
    rows = [(f"R{j:03d}", levels[i], float(y[j, i])) for j in range(y.shape[0]) if keep[j] for i in range(y.shape[1])]
    return pd.DataFrame(rows, columns=["participant", "treatment", "value"])


def _pool(participants: int, k: int, seed: int, likert: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cov = 0.5 * np.eye(k) + 0.5 + np.diag(np.linspace(0.0, 1.5, k))  # unequal variances: sphericity fails
    y = rng.multivariate_normal(np.linspace(0.0, 0.8, k), cov, size=participants)
    return np.clip(np.rint(4 + 1.3 * y), 1, 7) if likert else 80 + 15 * y


def _resamples(
    pool: np.ndarray, n: int, reps: int, seed: int, mask_share: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    idx = rng.integers(len(pool), size=(reps, n))
    keep = rng.random((reps, n)) >= mask_share
    return pool[idx], keep


@pytest.mark.parametrize(("k", "n", "likert", "mask"), [
    (3, 6, False, 0.0), (3, 12, True, 0.0), (3, 9, False, 0.25), (4, 10, False, 0.0), (2, 8, False, 0.0),
    (3, 3, False, 0.0),
])
def test_rm_anova_equals_the_reports(k: int, n: int, likert: bool, mask: float) -> None:
    levels = [f"T{i}" for i in range(k)]
    y, keep = _resamples(_pool(18, k, seed=k + n, likert=likert), n, reps=12, seed=n, mask_share=mask)
    fast = vectorised.rm_anova(y, keep)
    for r in range(len(y)):
        try:
            slow = rm_anova(_long(y[r], keep[r], levels), "value", "treatment", "participant")
        except InsufficientData:
            assert not np.isfinite(fast.p[r]) and not np.isfinite(fast.gate(0.05)[r])
            continue
        assert fast.n[r] == slow["n"]
        for key, value in (("F", fast.F), ("p", fast.p), ("eps_gg", fast.eps_gg), ("mauchly_p", fast.mauchly_p),
                           ("p_gg", fast.p_gg)):
            expected = slow[key]
            if np.isnan(expected):
                assert np.isnan(value[r]), (key, r)
            elif key == "mauchly_p" and expected < 1e-6:
                # A resample of repeated participants can make the covariance (near) singular: W is 0 up to
                # rounding, which each computation rounds its own way; both reject sphericity outright.
                assert value[r] < 1e-6, (key, r)
            else:
                assert value[r] == pytest.approx(expected, rel=RTOL, abs=1e-12), (key, r)


def test_mauchly_rejects_in_some_resamples_so_the_gate_is_exercised() -> None:
    y, keep = _resamples(_pool(18, 3, seed=1), 12, reps=200, seed=2)
    fast = vectorised.rm_anova(y, keep)
    rejects = fast.mauchly_p < 0.05
    assert 0 < rejects.sum() < len(y)
    assert np.array_equal(fast.gate(0.05)[rejects], fast.p_gg[rejects])
    assert np.array_equal(fast.gate(0.05)[~rejects], fast.p[~rejects])


@pytest.mark.parametrize(("likert", "mask"), [(False, 0.0), (True, 0.0), (False, 0.3)])
def test_paired_t_and_its_corrections_equal_the_reports(likert: bool, mask: float) -> None:
    levels = ["T0", "T1", "T2"]
    y, keep = _resamples(_pool(18, 3, seed=4, likert=likert), 8, reps=15, seed=5, mask_share=mask)
    pairs = list(itertools.combinations(range(3), 2))
    tests = [vectorised.paired_t(y[..., i], y[..., j], keep) for i, j in pairs]
    p = np.stack([t.p for t in tests], axis=1)
    holm, bonferroni = vectorised.adjust(p, "holm"), vectorised.adjust(p, "bonferroni")
    for r in range(len(y)):
        if keep[r].sum() < 2:
            assert np.isnan(p[r]).all()
            continue
        slow = paired_ttests(_long(y[r], keep[r], levels), "value", "treatment", "participant", levels)
        for col, row in slow.iterrows():
            for key, fast in (("t", tests[col].t[r]), ("p", p[r, col]), ("mean_diff", tests[col].mean_diff[r]),
                              ("p_holm", holm[r, col]), ("p_bonferroni", bonferroni[r, col])):
                if np.isnan(row[key]):
                    assert np.isnan(fast), (key, r, col)
                else:
                    assert fast == pytest.approx(row[key], rel=RTOL, abs=1e-12), (key, r, col)


def test_identical_differences_follow_the_reports_conventions() -> None:
    a = np.array([[3.0, 4.0, 5.0], [3.0, 4.0, 5.0]])
    b = np.array([[2.0, 3.0, 4.0], [3.0, 4.0, 5.0]])  # differences all 1 (p = 0), then all 0 (NaN)
    keep = np.ones_like(a, bool)
    fast = vectorised.paired_t(a, b, keep)
    assert fast.p[0] == 0.0 and fast.t[0] == np.inf
    assert np.isnan(fast.p[1]) and np.isnan(fast.t[1])
    for r, expected_p in ((0, 0.0), (1, float("nan"))):
        slow = paired_ttests(_long(np.stack([a[r], b[r]], axis=1), keep[r], ["A", "B"]), "value", "treatment",
                             "participant", ["A", "B"]).iloc[0]
        assert (np.isnan(slow["p"]) and np.isnan(expected_p)) or slow["p"] == expected_p
    ni = vectorised.noninferiority(a, b, keep, margin_pct=10.0, lower_is_better=True)
    assert ni[0] == 1.0  # a is worse by 1 in every case, more than the 10 % margin (0.3)
    assert ni[1] == 0.0  # no difference at all: inside any margin


@pytest.mark.parametrize(("lower", "margin", "mask"), [(True, 20.0, 0.0), (False, 10.0, 0.0), (True, 5.0, 0.3)])
def test_noninferiority_equals_the_reports(lower: bool, margin: float, mask: float) -> None:
    y, keep = _resamples(_pool(18, 2, seed=7), 10, reps=15, seed=8, mask_share=mask)
    fast = vectorised.noninferiority(y[..., 1], y[..., 0], keep, margin, lower)
    decisions = []
    for r in range(len(y)):
        long = _long(y[r], keep[r], ["ref", "new"])
        try:
            slow = noninferiority(long, "value", "treatment", "participant", "new", "ref", margin, lower, 0.05)
        except InsufficientData:
            assert np.isnan(fast[r])
            continue
        assert fast[r] == pytest.approx(slow["p"], rel=RTOL, abs=1e-12)
        assert bool(fast[r] < 0.05) == slow["noninferior"]
        decisions.append(slow["noninferior"])
    assert decisions  # some resamples were compared


def test_too_few_participants_and_a_non_positive_reference_give_nan() -> None:
    y = np.array([[[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]]])
    one = np.array([[True, False]])
    assert np.isnan(vectorised.rm_anova(y, one).p).all()
    assert np.isnan(vectorised.paired_t(y[..., 0], y[..., 1], one).p).all()
    negative = np.array([[-1.0, -2.0, -3.0]])
    assert np.isnan(vectorised.noninferiority(negative + 1, negative, np.ones((1, 3), bool), 20.0, True)).all()
