"""The neural posterior's handling of its input: a statistic that every simulation gave the same value (a failure
count no simulated pilot had) is left out, so the paper's different value cannot throw the posterior off."""

from __future__ import annotations

import numpy as np
import pytest

from study.calibration.inference import Posterior, constant_statistics
from study.calibration.spec import Parameter
from study.errors import UserError

PARAMETERS = (Parameter("population.a", 0.0, 1.0), Parameter("population.b", 0.0, 1.0))
TRUTH = (0.3, 0.7)


def _simulations(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two informative statistics (each parameter plus noise) and a third that is 0 in every simulation."""
    rng = np.random.default_rng(seed)
    theta = rng.random((n, 2))
    x = np.c_[theta + rng.normal(0.0, 0.03, theta.shape), np.zeros(n)]
    return theta, x


def test_constant_statistics_names_the_columns_with_one_value() -> None:
    x = np.array([[1.0, 0.0, 2.0], [1.5, 0.0, 2.0], [0.5, 0.0, 2.0]])
    assert constant_statistics(x) == (1, 2)
    assert constant_statistics(x[:1]) == (0, 1, 2)  # one simulation: nothing varies
    assert constant_statistics(np.empty((0, 3))) == ()


def test_a_statistic_no_simulation_varied_is_left_out_and_the_posterior_finds_the_truth() -> None:
    theta, x = _simulations(200, seed=3)
    # The paper's value of the third statistic (2 failures) is one no simulation gave.
    posterior = Posterior(PARAMETERS, theta, x, [*TRUTH, 2.0], seed=1, max_epochs=400)
    assert posterior.constant == (2,)
    samples = posterior.sample(2000, seed=2)
    for j, truth in enumerate(TRUTH):
        low, high = np.quantile(samples[:, j], [0.05, 0.95])
        assert low < truth < high, (j, low, high)
        assert high - low < 0.4  # informative: the prior's 90 % interval is 0.9 wide
        assert np.median(samples[:, j]) == pytest.approx(truth, abs=0.1)


def test_only_constant_statistics_are_refused_in_one_line() -> None:
    theta, x = _simulations(40, seed=4)
    with pytest.raises(UserError, match="same in all 40 simulations") as err:
        Posterior(PARAMETERS, theta, x[:, 2:], [2.0], seed=1, max_epochs=10)
    assert "\n" not in str(err.value)
