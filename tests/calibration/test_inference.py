"""The neural posterior's input: the statistics the simulations do not cover (one value in every simulation, or
a paper value outside all of theirs: a failure count the simulated pilots rarely or never had) are left out, so
the paper's value there cannot throw the posterior off."""

from __future__ import annotations

import numpy as np
import pytest

from study.calibration.inference import Posterior, uncovered_statistics
from study.calibration.spec import Parameter
from study.errors import UserError

PARAMETERS = (Parameter("population.a", 0.0, 1.0), Parameter("population.b", 0.0, 1.0))
TRUTH = (0.3, 0.7)


def _simulations(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two informative statistics (each parameter plus noise), a third that is 0 in every simulation and a
    fourth that is 0 but in one simulation, 1 there (a failure count)."""
    rng = np.random.default_rng(seed)
    theta = rng.random((n, 2))
    rare = np.zeros(n)
    rare[n // 2] = 1.0
    x = np.c_[theta + rng.normal(0.0, 0.03, theta.shape), np.zeros(n), rare]
    return theta, x


def test_uncovered_statistics_are_the_constant_ones_and_those_the_paper_lies_outside_of() -> None:
    x = np.array([[1.0, 0.0, 2.0, 0.0], [1.5, 0.0, 2.0, 1.0], [0.5, 0.0, 2.0, 0.0]])
    assert uncovered_statistics(x, [1.2, 0.0, 2.0, 0.5]) == (1, 2)  # a constant is no news, whatever the paper's
    assert uncovered_statistics(x, [1.5, 0.0, 3.0, 2.0]) == (1, 2, 3)  # 2 failures where the most was 1
    assert uncovered_statistics(x, [0.4, 0.0, 2.0, 0.0]) == (0, 1, 2)  # below the smallest
    assert uncovered_statistics(np.empty((0, 3)), [0.0, 0.0, 0.0]) == ()


def test_statistics_the_simulations_do_not_cover_are_left_out_and_the_posterior_finds_the_truth() -> None:
    theta, x = _simulations(200, seed=3)
    # The paper's values of the third and fourth statistics (2 failures each) are beyond every simulation's.
    posterior = Posterior(PARAMETERS, theta, x, [*TRUTH, 2.0, 2.0], seed=1, max_epochs=400)
    assert posterior.uncovered == (2, 3)
    samples = posterior.sample(2000, seed=2)
    for j, truth in enumerate(TRUTH):
        low, high = np.quantile(samples[:, j], [0.05, 0.95])
        assert low < truth < high, (j, low, high)
        assert high - low < 0.4  # informative: the prior's 90 % interval is 0.9 wide
        assert np.median(samples[:, j]) == pytest.approx(truth, abs=0.1)


def test_only_uncovered_statistics_are_refused_in_one_line() -> None:
    theta, x = _simulations(40, seed=4)
    with pytest.raises(UserError, match="no target's statistic is covered by the 40 simulations") as err:
        Posterior(PARAMETERS, theta, x[:, 2:], [2.0, 2.0], seed=1, max_epochs=10)
    assert "\n" not in str(err.value)
