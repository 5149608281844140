"""The report's cross-fitting: every check pilot is re-answered by a response model fitted on other pilots
(its fold's complement), never on its own answers; pilot i is in fold i mod folds."""

from __future__ import annotations

from pathlib import Path

import pytest

from study.calibration.report import fold_models


@pytest.mark.parametrize("folds", [2, 3, 10])
def test_every_pilot_is_answered_by_a_model_fitted_on_the_other_folds_only(folds: int) -> None:
    dbs = [Path(f"checks/c{i + 1:02d}/pilot.db") for i in range(10)]
    fitted_on: list[tuple[Path, ...]] = []

    def fit(train: list[Path]) -> int:  # the "model" is the index of the fit that made it
        fitted_on.append(tuple(train))
        return len(fitted_on) - 1

    models = fold_models(dbs, folds, fit)
    assert len(fitted_on) == folds  # one fit per fold
    for i, (db, model) in enumerate(zip(dbs, models, strict=True)):
        assert db not in fitted_on[model]
        assert set(fitted_on[model]) == {d for j, d in enumerate(dbs) if j % folds != i % folds}


def test_two_folds_are_the_even_and_the_odd_pilots() -> None:
    dbs = [Path(f"c{i + 1:02d}") for i in range(5)]
    models = fold_models(dbs, 2, lambda train: tuple(p.name for p in train))
    # c01, c03, c05 (seeds check, check + 2, ...) are answered by the fit on c02 and c04, and the other way round.
    assert models == [("c02", "c04"), ("c01", "c03", "c05")] * 2 + [("c02", "c04")]


@pytest.mark.parametrize("folds", [1, 6])
def test_a_fold_count_that_leaves_a_fold_empty_or_a_fit_without_pilots_is_refused(folds: int) -> None:
    with pytest.raises(ValueError, match="folds of 5 pilots"):
        fold_models([Path(f"c{i}") for i in range(5)], folds, lambda train: 0)
