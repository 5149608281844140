"""vosa.arrays' small-vector helpers equal numpy's values bit for bit, which keeps a seeded pilot's numbers when code
moves to them."""

from __future__ import annotations

import numpy as np
import pytest

from vosa.arrays import all_finite, any_nonzero, norm


@pytest.mark.parametrize("size", [2, 3, 6, 7])
def test_norm_equals_numpy_bit_for_bit(size: int) -> None:
    rng = np.random.default_rng(size)
    for _ in range(2000):
        v = rng.normal(size=size) * 10.0 ** rng.uniform(-8, 4)
        assert norm(v) == np.linalg.norm(v)
        assert norm(v[:2]) == np.linalg.norm(v[:2])  # a view, as the loop takes x-y parts


def test_norm_of_zero_and_a_known_vector() -> None:
    assert norm(np.zeros(3)) == 0.0
    assert norm(np.array([3.0, 4.0, 12.0])) == 13.0
    assert isinstance(norm(np.array([1.0, 2.0])), float)


@pytest.mark.parametrize(
    "values",
    [[0.0, 0.0, 0.0], [-0.0, 0.0, -0.0], [0.0, 1e-300, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, -np.inf], [1.0, 2.0, 3.0],
     [5e-324, 0.0], []],
)
def test_any_nonzero_and_all_finite_agree_with_numpy(values: list[float]) -> None:
    v = np.array(values, dtype=float)
    assert any_nonzero(v) == bool(np.any(v))
    assert all_finite(v) == bool(np.all(np.isfinite(v)))
    assert any_nonzero(v[:2]) == bool(np.any(v[:2]))
