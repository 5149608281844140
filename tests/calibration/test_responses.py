"""The response-model fit: an ordered probit on features recovers known weights from aggregate answers (cell
answer counts, and cell means with standard errors as the paper gives them); a cell's mean and standard error
become a distribution with that mean and SD; the fit on a pilot's stored answers reads their features."""

from __future__ import annotations

import math

import numpy as np
import pytest

from study.calibration.responses import (
    AnswerRecord,
    LikertCell,
    cell_distribution,
    fit_cells,
    fit_individual,
    fit_responses,
)

BETA = np.array([1.2, -0.8])
TAU = np.array([-2.0, -1.2, -0.4, 0.4, 1.2, 2.0])


def _synthetic(cells: int = 9, per_cell: int = 150, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features (cell-specific means, within-cell spread) and answers 1-7 of the known ordered probit."""
    rng = np.random.default_rng(seed)
    means = rng.uniform(-1.2, 1.2, (cells, 2))
    x = np.vstack([means[c] + 0.3 * rng.standard_normal((per_cell, 2)) for c in range(cells)])
    cell = np.repeat(np.arange(cells), per_cell)
    answers = np.searchsorted(TAU, x @ BETA + rng.standard_normal(len(x))) + 1
    return x, cell, answers


def test_known_weights_are_recovered_from_each_cells_answer_counts() -> None:
    x, cell, answers = _synthetic()
    cells = cell.max() + 1
    n = np.bincount(cell)
    shares = np.vstack([np.bincount(answers[cell == c], minlength=8)[1:] / n[c] for c in range(cells)])
    beta, se, tau, converged = fit_cells(x, cell, shares, n, np.zeros(2), np.linspace(-2.5, 2.5, 6), prior_sd=10.0)
    assert converged
    assert beta == pytest.approx(BETA, abs=0.15)
    assert np.all(np.abs(beta - BETA) < 3 * se)
    assert tau == pytest.approx(TAU, abs=0.2)


def test_known_weights_are_recovered_from_cell_means_and_standard_errors() -> None:
    x, cell, answers = _synthetic(seed=2)
    n = np.bincount(cell)
    shares = np.vstack([cell_distribution(float(answers[cell == c].mean()),
                                          float(answers[cell == c].std(ddof=1) / math.sqrt(n[c])), int(n[c]))
                        for c in range(cell.max() + 1)])
    beta, _, _, _ = fit_cells(x, cell, shares, n, np.zeros(2), np.linspace(-2.5, 2.5, 6), prior_sd=10.0)
    assert beta == pytest.approx(BETA, abs=0.2)


def test_individual_answers_fit_with_ordered_models_own_fit() -> None:
    x, _, answers = _synthetic(seed=3)
    beta, tau = fit_individual(x, answers, 7)
    assert beta == pytest.approx(BETA, abs=0.12) and tau == pytest.approx(TAU, abs=0.2)


@pytest.mark.parametrize(("mean", "se"), [(2.06, 0.37), (6.22, 0.25), (4.5, 0.32)])
def test_a_cells_mean_and_standard_error_become_a_distribution_with_that_mean_and_sd(mean: float, se: float) -> None:
    p = cell_distribution(mean, se, 18)
    levels = np.arange(1, 8)
    assert p.sum() == pytest.approx(1.0) and np.all(p >= 0)
    assert p @ levels == pytest.approx(mean, abs=0.01)
    assert math.sqrt(p @ (levels - mean) ** 2) == pytest.approx(se * math.sqrt(18), abs=0.02)


def test_the_fit_on_stored_answers_moves_each_cell_toward_the_paper() -> None:
    rng = np.random.default_rng(4)
    records = []
    for treatment, fight in (("teleop", 0.0), ("sag", 0.5), ("vosa", 0.9)):
        for i in range(30):
            f = {"fight": float(np.clip(fight + 0.1 * rng.standard_normal(), 0, 1)), "robot_alone": 0.2,
                 "failures_before": 0.0, "never_succeeded": 0.0}
            records.append(AnswerRecord(f"P{i}", "shelving", treatment, f, {"control": 4}))
    # "control" falls with fighting; the paper's cells say it falls faster than the hand-set weight (-2.5).
    cells = [LikertCell("shelving", "teleop", "control", 6.2, 0.3), LikertCell("shelving", "sag", "control", 3.5, 0.3),
             LikertCell("shelving", "vosa", "control", 1.8, 0.3)]
    (fit,) = fit_responses(records, cells, prior_sd=3.0)
    assert set(fit.fixed) == {"robot_alone", "failures_before", "never_succeeded"}  # constant: not fitted
    assert fit.coefficients[fit.features.index("robot_alone")] == pytest.approx(-0.5 / 0.837, abs=1e-3)
    fight = fit.coefficients[fit.features.index("fight")]
    assert fight < -2.5 / 0.837  # steeper than the hand-set prior, in probit units
    for _, _, paper, model in fit.cells:
        assert model == pytest.approx(paper, abs=0.4)
