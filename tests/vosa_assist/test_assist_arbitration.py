"""Eq. 3 and Fig. 3: alpha at the authors' thresholds, idle takeover, the norm cap and the speed."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from vosa.arbitration import (
    ALPHA_FUNCTIONS,
    ALPHA_MAX,
    blend,
    cap_norm,
    default_alpha_params,
    make_alpha_function,
)

UX = np.array([1.0, 0.0, 0.0])
UY = np.array([0.0, 1.0, 0.0])
ZERO = np.zeros(3)
piecewise, linear, sigmoid = (make_alpha_function(name) for name in ("piecewise", "linear", "sigmoid"))


@pytest.mark.parametrize(("c", "alpha"), [(0.0, 0.0), (0.39, 0.0), (0.4, 0.0), (0.55, 0.4), (0.7, 0.8), (0.95, 0.8)])
def test_piecewise_at_the_authors_thresholds(c: float, alpha: float) -> None:
    assert piecewise(c) == pytest.approx(alpha, abs=1e-12)


def test_piecewise_is_linear_on_the_half_open_ramp() -> None:
    assert piecewise(0.4 + 1e-9) > 0.0
    assert piecewise(0.7 - 1e-9) < 0.8
    assert piecewise(0.625) == pytest.approx(0.8 * 0.225 / 0.3)
    assert make_alpha_function("piecewise", alpha_max=1.0)(0.55) == pytest.approx(0.5)
    assert make_alpha_function("piecewise", 0.6, low=0.3, high=0.5)(0.5) == pytest.approx(0.6)


def test_linear_and_sigmoid() -> None:
    assert linear(0.0) == 0.0 and linear(0.5) == pytest.approx(0.4) and linear(1.0) == pytest.approx(0.8)
    assert make_alpha_function("linear", low=0.5, high=1.0)(0.75) == pytest.approx(0.4)
    assert linear(-1.0) == 0.0 and linear(2.0) == pytest.approx(0.8)
    assert sigmoid(0.55) == pytest.approx(0.4)
    assert sigmoid(0.0) < 1e-4 and sigmoid(1.0) > 0.8 - 1e-3
    assert make_alpha_function("sigmoid", steepness=1e4)(-100.0) == 0.0  # no overflow
    cs = np.linspace(0, 1, 101)
    assert np.all(np.diff([sigmoid(c) for c in cs]) > 0)


def test_registry_by_name_binds_parameters() -> None:
    assert set(ALPHA_FUNCTIONS) == {"piecewise", "linear", "sigmoid"}
    f = make_alpha_function("piecewise", alpha_max=1.0, low=0.2, high=0.6)
    assert f(0.4) == pytest.approx(0.5)
    assert make_alpha_function("sigmoid", midpoint=0.3)(0.3) == pytest.approx(0.4)


@pytest.mark.parametrize(
    ("name", "params", "message"),
    [
        ("stepwise", {}, "unknown alpha function 'stepwise'; expected one of: linear, piecewise, sigmoid"),
        ("piecewise", {"midpoint": 0.5}, "has no parameter 'midpoint'"),
        ("piecewise", {"low": 0.7, "high": 0.4}, "needs low < high"),
        ("sigmoid", {"steepness": 0.0}, "needs steepness > 0"),
        ("piecewise", {"low": -0.1}, "needs low >= 0 and <= 1"),
        ("sigmoid", {"midpoint": 1.5}, "needs midpoint >= 0 and <= 1"),
    ],
)
def test_registry_errors_are_clear(name: str, params: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        make_alpha_function(name, **params)
    with pytest.raises(ValueError, match="alpha_max must lie in"):
        make_alpha_function("linear", alpha_max=1.5)


def test_the_declared_parameters_are_the_functions_own_and_carry_the_authors_defaults() -> None:
    """The declaration table is the one source of the names and defaults: it must name exactly each
    function's parameters, and the defaults must be the paper's (Fig. 3: 0.4, 0.7, 0.8)."""
    for name, spec in ALPHA_FUNCTIONS.items():
        signature = list(inspect.signature(spec.function).parameters)
        assert signature == ["c", "alpha_max", *spec.parameter_names], name
    assert ALPHA_MAX == 0.8
    assert default_alpha_params("piecewise") == {"low": 0.4, "high": 0.7}
    assert default_alpha_params("linear") == {"low": 0.0, "high": 1.0}
    assert default_alpha_params("sigmoid") == {"midpoint": 0.55, "steepness": 20.0}
    with pytest.raises(ValueError, match="unknown alpha function 'ramp'"):
        default_alpha_params("ramp")


def test_blend_is_eq3_before_the_cap() -> None:
    """u = (1 - alpha) u_h + alpha u_r, on vectors whose blend stays inside the unit ball (no cap)."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        u_h, u_r = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
        c = float(rng.uniform(0.0, 1.0))
        b = blend(u_h, u_r, c, idle_takeover=False)
        assert b.alpha == piecewise(c)
        np.testing.assert_allclose(b.u, (1.0 - b.alpha) * u_h + b.alpha * u_r, rtol=0, atol=1e-15)


def test_blend_with_input_uses_alpha_of_c_and_never_more_than_alpha_max() -> None:
    b = blend(UX, UY, 0.55)
    assert b.alpha == pytest.approx(0.4) and not b.takeover
    np.testing.assert_allclose(b.u, [0.6, 0.4, 0.0])
    for c in (0.7, 0.9, 1.0):
        assert blend(UX, UY, c).alpha == pytest.approx(0.8)


def test_idle_takeover_gives_the_robot_full_control_above_the_threshold() -> None:
    b = blend(ZERO, UY, 0.41)
    assert b.alpha == 1.0 and b.takeover
    np.testing.assert_allclose(b.u, UY)
    np.testing.assert_allclose(b.velocity, 0.05 * UY)
    # At or below 0.4, with no input, the arm stands still (the authors' strict '>').
    for c in (0.4, 0.2):
        b = blend(ZERO, UY, c)
        assert b.alpha == 0.0 and not b.takeover and np.all(b.velocity == 0.0)


def test_idle_takeover_off_applies_eq3_as_written() -> None:
    b = blend(ZERO, UY, 0.9, idle_takeover=False)
    assert b.alpha == pytest.approx(0.8) and not b.takeover
    np.testing.assert_allclose(b.u, 0.8 * UY)
    b = blend(ZERO, UY, 0.5, idle_takeover=True, idle_threshold=0.6)
    assert b.alpha == 0.0


def test_no_goal_leaves_the_human_in_control() -> None:
    b = blend(UX, ZERO, None)
    assert b.alpha == 0.0
    np.testing.assert_allclose(b.u, UX)
    assert np.all(blend(ZERO, ZERO, None).u == 0.0)


def test_norm_cap_and_speed() -> None:
    np.testing.assert_allclose(cap_norm(np.array([3.0, 4.0, 0.0])), [0.6, 0.8, 0.0])
    short = np.array([0.3, 0.0, 0.0])
    assert cap_norm(short) is short
    b = blend(np.array([1.0, 1.0, 0.0]), ZERO, 0.1)  # a non-normalised human vector longer than 1
    assert np.linalg.norm(b.u) == pytest.approx(1.0)
    np.testing.assert_allclose(b.velocity, b.u * 0.05)
    b = blend(UX, UY, 0.55, speed_m_s=0.1)
    np.testing.assert_allclose(b.velocity, [0.06, 0.04, 0.0])
