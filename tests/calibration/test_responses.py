"""The response-model fit: an ordered probit on features recovers known weights from aggregate answers (cell
answer counts, and cell means with standard errors as the paper gives them), and the answer model's own known
weights and cut points in scale points; a cell's mean and standard error become a distribution with that mean
and SD; the fit on a pilot's stored answers reads their features; the fit is the [responses] table a pilot
reads."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from study.calibration.responses import (
    HAND_SET_NOISE,
    AnswerRecord,
    ItemFit,
    LikertCell,
    cell_distribution,
    fit_cells,
    fit_cells_full,
    fit_individual,
    fit_responses,
    fitted_model,
    hand_set_prior,
    responses_toml,
)
from study.errors import UserError
from study.protocol import LikertItem, Questionnaire
from study.responses import HAND_SET_RESPONSES, Features, ItemResponse, ResponseModel, answer_items, draw_style

PAPER = Path(__file__).resolve().parents[2] / "protocols" / "calibrations" / "paper.toml"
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


def _fighting_records() -> list[AnswerRecord]:
    """30 simulated answers per shelving treatment whose "fight" feature rises from Teleop to VOSA (the other
    features constant)."""
    rng = np.random.default_rng(4)
    records = []
    for treatment, fight in (("teleop", 0.0), ("sag", 0.5), ("vosa", 0.9)):
        for i in range(30):
            f = {"fight": float(np.clip(fight + 0.1 * rng.standard_normal(), 0, 1)), "robot_alone": 0.2,
                 "failures_before": 0.0, "never_succeeded": 0.0, "robot_share": 0.6}
            records.append(AnswerRecord(f"P{i}", "shelving", treatment, f, {"control": 4}))
    return records


CONTROL_CELLS = [LikertCell("shelving", treatment, "control", mean, 0.3)
                 for treatment, mean in (("teleop", 6.2), ("sag", 3.5), ("vosa", 1.8))]


def test_the_fit_on_stored_answers_moves_each_cell_toward_the_paper() -> None:
    records = _fighting_records()
    # "control" falls with fighting; the paper's cells say it falls faster than the hand-set weight (-2.5).
    cells = CONTROL_CELLS
    (fit,) = fit_responses(records, cells, prior_sd=3.0)
    assert set(fit.fixed) == {"robot_alone", "failures_before", "never_succeeded", "robot_share"}  # constant
    assert fit.coefficients[fit.features.index("robot_alone")] == pytest.approx(-0.5 / 0.837, abs=1e-3)
    fight = fit.coefficients[fit.features.index("fight")]
    assert fight < -2.5 / 0.837  # steeper than the hand-set prior, in probit units
    for _, _, paper, model in fit.cells:
        assert model == pytest.approx(paper, abs=0.4)


def test_a_narrow_prior_holds_the_fit_at_the_hand_set_model_and_a_wide_one_lets_the_cells_move_it() -> None:
    records, cells = _fighting_records(), CONTROL_CELLS
    prior = HAND_SET_RESPONSES.items["control"].weights["fight"] / HAND_SET_NOISE
    misses = {}
    for prior_sd in (0.05, 1.0, 3.0):
        (fit,) = fit_responses(records, cells, prior_sd=prior_sd)
        fight = fit.coefficients[fit.features.index("fight")]
        misses[prior_sd] = max(abs(paper - model) for _, _, paper, model in fit.cells)
        if prior_sd == 0.05:
            assert fight == pytest.approx(prior, abs=0.15)  # held near the hand-set weight
    assert misses[0.05] > misses[1.0] > misses[3.0]


def test_the_calibration_files_prior_sd_is_the_one_the_report_fits_with(monkeypatch: pytest.MonkeyPatch,
                                                                         tmp_path: Path) -> None:
    import study.calibration.responses as responses
    from study.calibration.report import fit_response_model
    from study.calibration.spec import load_calibration

    text = (PAPER.read_text().replace("prior_sd = 2.0", "prior_sd = 2.5", 1)
            .replace('"../', f'"{PAPER.parent.parent}/'))  # the copy names the protocol and population absolutely
    copy = tmp_path / "paper.toml"
    copy.write_text(text)
    seen: list[float] = []
    monkeypatch.setattr(responses, "read_answers", lambda dbs: [])
    monkeypatch.setattr(responses, "fit_responses", lambda records, cells, **kw: seen.append(kw["prior_sd"]) or [])
    monkeypatch.setattr(responses, "fitted_model", lambda fits: HAND_SET_RESPONSES)
    fit_response_model(load_calibration(copy), [tmp_path / "c01.db"])
    assert seen == [2.5]


def _answers_of_the_model(model: ResponseModel, cells: int = 12, per_cell: int = 200,
                          seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features per cell (fight and relative time; within-cell spread) and the frustration answers the real
    answer model (``draw_style`` per person, ``answer_items``) gives them: one person per answer."""
    rng = np.random.default_rng(seed)
    centres = np.column_stack([rng.uniform(0.0, 1.0, cells), rng.uniform(-0.8, 0.8, cells)])
    questionnaire = Questionnaire((LikertItem("frustration", "How frustrating?", ("no", "yes"), False),))
    x, cell, answers = [], [], []
    for c in range(cells):
        for i in range(per_cell):
            fight, log_time = np.clip(centres[c] + 0.1 * rng.standard_normal(2), [0.0, -1.5], [1.0, 1.5])
            feat = Features(float(log_time), 0.5, float(fight), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            code = f"C{c}P{i}"
            got = answer_items(model.latent_scores(feat), draw_style(seed, code, model), questionnaire,
                               f"t/{c}", model)
            x.append([fight, log_time])
            cell.append(c)
            answers.append(got["frustration"])
    return np.array(x), np.array(cell), np.array(answers)


def test_known_weights_and_cut_points_of_the_answer_model_are_recovered_in_scale_points() -> None:
    # The answer model with known weights and cut points (a frustration that piles up at 1: raised low cut
    # points) makes the answers; the probit fit of each cell's answer counts, turned back into the model's units,
    # recovers both within 3 standard errors. spread_log_sd 0: the probit is then the model exactly.
    items = dict(HAND_SET_RESPONSES.items)
    items["frustration"] = ItemResponse({"fight": 2.5, "log_time_ratio": 1.5}, {},
                                        (2.6, 3.3, 4.0, 4.6, 5.3, 6.1))
    truth = dataclasses.replace(HAND_SET_RESPONSES, items=items, spread_log_sd=0.0)
    x, cell, answers = _answers_of_the_model(truth)
    n = np.bincount(cell)
    shares = np.vstack([np.bincount(answers[cell == c], minlength=8)[1:] / n[c] for c in range(cell.max() + 1)])
    beta0, tau0 = hand_set_prior("frustration", ("fight", "log_time_ratio"), 7)
    beta, bse, tau, tse, converged = fit_cells_full(x, cell, shares, n, beta0, tau0, prior_sd=10.0)
    assert converged
    fit = ItemFit("frustration", ("fight", "log_time_ratio"), tuple(beta), tuple(bse), tuple(tau), (),
                  threshold_errors=tuple(tse))
    model = fitted_model([fit], truth)
    unit = truth.probit_unit
    weights = model.items["frustration"].weights
    for j, name in enumerate(("fight", "log_time_ratio")):
        assert abs(weights[name] - truth.items["frustration"].weights[name]) < 3 * bse[j] * unit, name
    cuts = np.array(model.cut_points_for("frustration"))
    assert np.all(np.abs(cuts - np.array(truth.cut_points_for("frustration"))) < 3 * tse * unit)
    assert np.all(tse * unit < 0.25)  # the intervals are tight enough to mean something
    assert model.items["frustration"].combines == {} and model.bias_sd == truth.bias_sd


def test_the_fitted_model_is_the_table_a_pilot_reads() -> None:
    records = [AnswerRecord(f"P{i}", "shelving", t, {"fight": f + 0.05 * (i % 5), "robot_alone": 0.1 * (i % 3),
                                                     "failures_before": 0.0, "never_succeeded": 0.0,
                                                     "robot_share": 0.2 * (i % 2)}, {"control": 4})
               for t, f in (("teleop", 0.0), ("sag", 0.4), ("vosa", 0.8)) for i in range(20)]
    cells = [LikertCell("shelving", "teleop", "control", 6.2, 0.3), LikertCell("shelving", "sag", "control", 3.5, 0.3),
             LikertCell("shelving", "vosa", "control", 2.0, 0.3)]
    fits = fit_responses(records, cells)
    model = fitted_model(fits)
    text = responses_toml(model, fits, "a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\n")
    read = ResponseModel.from_mapping(tomllib.loads(text)["responses"], "responses.toml")
    assert read == model
    (fit,) = fits
    unit = HAND_SET_RESPONSES.probit_unit
    assert read.items["control"].weights["fight"] == pytest.approx(fit.coefficients[fit.features.index("fight")]
                                                                   * unit)
    assert read.items["control"].cut_points == pytest.approx(tuple(4.0 + t * unit for t in fit.thresholds))
    assert read.items["helpfulness"] == HAND_SET_RESPONSES.items["helpfulness"]  # not fitted: as the prior


def test_a_fit_on_another_scale_is_not_turned_into_the_models_cut_points() -> None:
    fit = ItemFit("trust", ("belief",), (1.0,), (0.1,), (-1.0, 0.0, 1.0, 2.0), ())
    with pytest.raises(UserError, match="trust has 4 thresholds; the response model's cut points are those of a "
                                        "1-7 scale"):
        fitted_model([fit])
