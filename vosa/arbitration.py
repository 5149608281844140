"""Arbitration (paper eq. 3, Fig. 3): how much of the command the robot takes over.

alpha(c) maps the predicted goal's confidence c to the robot's share of the command; the blended direction
u = (1 - alpha) u_h + alpha u_r (eq. 3) is capped at norm 1 and scaled by the end-effector speed.

This module is the one place for the alpha functions' names, parameters and defaults: ``ALPHA_FUNCTIONS``
declares each function with its parameters (default and allowed range), ``ALPHA_MAX`` is the default cap,
``DEFAULT_ALPHA_FUNCTION`` the default function and ``default_alpha_params(name)`` a function's defaults. The
protocol's ``[assistance]`` table, the assistance's config and the analysis's Fig. 3 all read them from here.

Alpha functions, all capped at ``alpha_max`` (0.8 by default: the human always keeps some control):

- ``piecewise`` (the default, the authors'): 0 for c < low (0.4); linear from 0 at c = low to alpha_max at
  c = high (0.7), i.e. on [low, high); alpha_max for c >= high. Parameters: low, high.
- ``linear``: alpha_max * clip((c - low) / (high - low), 0, 1) with low = 0, high = 1 by default, i.e.
  alpha = alpha_max * c. Parameters: low, high.
- ``sigmoid``: alpha_max / (1 + exp(-steepness (c - midpoint))), midpoint 0.55 (the centre of the authors'
  ramp) and steepness 20 per unit of c by default; never exactly 0 or alpha_max. Parameters: midpoint,
  steepness.

``make_alpha_function(name, alpha_max, **params)`` picks one by name (the protocol's ``alpha_function``) with
its parameters bound (the defaults for those not given); an unknown name or parameter, or a value out of its
range, is a ``ValueError`` naming what is known.

Idle takeover (the authors' code, not stated in the paper): when the human gives no input this tick and the
confidence exceeds 0.4, alpha = 1 and the robot drives on alone; with no input and lower confidence, alpha =
0 and the arm stands still. The user hands over control by letting go of the stick. With ``idle_takeover``
off, eq. 3 applies as written (u = alpha u_r when u_h = 0: the robot creeps on at alpha times the speed).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

ALPHA_MAX = 0.8
IDLE_THRESHOLD = 0.4
SPEED_M_S = 0.05
DEFAULT_ALPHA_FUNCTION = "piecewise"

AlphaFunction = Callable[[float], float]


def piecewise(c: float, alpha_max: float, low: float, high: float) -> float:
    """Fig. 3, the authors' alpha: 0 for c < low, alpha_max (c - low) / (high - low) on [low, high), alpha_max
    for c >= high. c: the predicted goal's confidence (eq. 2), unitless."""
    if c < low:
        return 0.0
    if c >= high:
        return alpha_max
    return alpha_max * (c - low) / (high - low)


def linear(c: float, alpha_max: float, low: float, high: float) -> float:
    """alpha = alpha_max clip((c - low) / (high - low), 0, 1): with low 0 and high 1, alpha = alpha_max c."""
    t = (c - low) / (high - low)
    return alpha_max * min(max(t, 0.0), 1.0)


def sigmoid(c: float, alpha_max: float, midpoint: float, steepness: float) -> float:
    """alpha = alpha_max / (1 + exp(-steepness (c - midpoint))): a smooth version of the authors' ramp."""
    z = -steepness * (c - midpoint)
    if z > 700.0:  # exp would overflow; the limit is 0
        return 0.0
    return alpha_max / (1.0 + math.exp(z))


@dataclass(frozen=True)
class AlphaParameter:
    """One parameter of an alpha function: its name (the protocol writes it ``alpha_<name>``), its default, and
    the range it must lie in: >= low (> low when ``low_open``), <= high (no upper bound when None). Confidences
    are unitless, in [0, 1]; a steepness is per unit of confidence."""

    name: str
    default: float
    low: float
    high: float | None = None
    low_open: bool = False
    meaning: str = ""

    def admits(self, value: float) -> bool:
        """Whether ``value`` lies in the parameter's range."""
        above = value > self.low if self.low_open else value >= self.low
        return above and (self.high is None or value <= self.high)

    @property
    def range_text(self) -> str:
        """The range in words: "a number >= 0 and <= 1", "a number > 0"."""
        parts = [f"{'>' if self.low_open else '>='} {self.low:g}"]
        if self.high is not None:
            parts.append(f"<= {self.high:g}")
        return "a number " + " and ".join(parts)


@dataclass(frozen=True)
class AlphaFunctionSpec:
    """An alpha function and its declared parameters (besides c and alpha_max). ``ordered``: the names of two
    parameters that must satisfy first < second (a ramp's low and high), or None."""

    function: Callable[..., float]
    parameters: tuple[AlphaParameter, ...]
    ordered: tuple[str, str] | None = None

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def defaults(self) -> dict[str, float]:
        """{parameter: default}."""
        return {p.name: p.default for p in self.parameters}


def _ramp(low: float, high: float) -> tuple[AlphaParameter, ...]:
    return (AlphaParameter("low", low, 0.0, 1.0, meaning="confidence where alpha starts rising from 0"),
            AlphaParameter("high", high, 0.0, 1.0, meaning="confidence where alpha reaches alpha_max"))


ALPHA_FUNCTIONS: Mapping[str, AlphaFunctionSpec] = {
    "piecewise": AlphaFunctionSpec(piecewise, _ramp(0.4, 0.7), ordered=("low", "high")),
    "linear": AlphaFunctionSpec(linear, _ramp(0.0, 1.0), ordered=("low", "high")),
    "sigmoid": AlphaFunctionSpec(sigmoid, (
        AlphaParameter("midpoint", 0.55, 0.0, 1.0, meaning="confidence where alpha is alpha_max / 2"),
        AlphaParameter("steepness", 20.0, 0.0, low_open=True, meaning="slope at the midpoint, per unit of c"),
    )),
}


def alpha_function_spec(name: str) -> AlphaFunctionSpec:
    """The declaration of the alpha function ``name``; ``ValueError`` naming the known ones when unknown."""
    try:
        return ALPHA_FUNCTIONS[name]
    except KeyError:
        known = ", ".join(sorted(ALPHA_FUNCTIONS))
        raise ValueError(f"unknown alpha function {name!r}; expected one of: {known}") from None


def default_alpha_params(name: str = DEFAULT_ALPHA_FUNCTION) -> dict[str, float]:
    """{parameter: default} of the alpha function ``name`` (``ValueError`` when unknown)."""
    return alpha_function_spec(name).defaults()


def make_alpha_function(name: str = DEFAULT_ALPHA_FUNCTION, alpha_max: float = ALPHA_MAX,
                        **params: float) -> AlphaFunction:
    """The alpha function ``name`` ("piecewise", "linear", "sigmoid") with its parameters bound.

    alpha_max must lie in [0, 1]; ``params`` are the function's own (``ALPHA_FUNCTIONS``), each defaulting to
    its declared default. Raises ``ValueError`` with one line naming the known functions or parameters on a
    wrong name or value.
    """
    spec = alpha_function_spec(name)
    allowed = list(spec.parameter_names)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(f"alpha function {name!r} has no parameter {unknown[0]!r}; expected one of: {allowed}")
    if not 0.0 <= alpha_max <= 1.0:
        raise ValueError(f"alpha_max must lie in [0, 1], got {alpha_max!r}")
    bound = {**spec.defaults(), **params}
    for p in spec.parameters:
        if not p.admits(bound[p.name]):
            raise ValueError(f"alpha function {name!r} needs {p.name} {p.range_text[len('a number '):]}, "
                             f"got {bound[p.name]!r}")
    if spec.ordered is not None:
        first, second = spec.ordered
        if not bound[first] < bound[second]:
            raise ValueError(f"alpha function {name!r} needs {first} < {second}, got {first}={bound[first]}, "
                             f"{second}={bound[second]}")
    fn: AlphaFunction = functools.partial(spec.function, alpha_max=alpha_max, **bound)
    return fn


_DEFAULT_ALPHA = make_alpha_function()


@dataclass(frozen=True, eq=False)
class Blend:
    """One tick's arbitration.

    alpha: the robot's share, in [0, alpha_max] while the human gives input, 1 on idle takeover. u: (3,)
    the blended direction after the norm cap (norm <= 1, unitless). velocity: (3,) m/s, base frame, u times
    the speed. takeover: the idle-takeover rule set alpha this tick.
    """

    alpha: float
    u: np.ndarray
    velocity: np.ndarray
    takeover: bool = False


def cap_norm(u: np.ndarray, limit: float = 1.0) -> np.ndarray:
    """u scaled down to norm ``limit`` when longer (a command longer than 1 is scaled to 1, so the arm never
    exceeds its speed); else u unchanged."""
    n = math.sqrt(float(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]))
    return u * (limit / n) if n > limit else u


def blend(
    u_h: np.ndarray,
    u_r: np.ndarray,
    confidence: float | None,
    alpha_function: AlphaFunction = _DEFAULT_ALPHA,
    idle_takeover: bool = True,
    idle_threshold: float = IDLE_THRESHOLD,
    speed_m_s: float = SPEED_M_S,
) -> Blend:
    """Alpha from the confidence, eq. 3 (u = (1 - alpha) u_h + alpha u_r), idle takeover, the norm cap and
    the speed. This is the only implementation of eq. 3.

    u_h: (3,) this tick's human direction (zero when the stick is at rest), unitless, base frame. u_r: (3,)
    the robot's direction to the predicted goal. confidence: its c (eq. 2), or None when there is no goal
    (alpha = 0, u = u_h). alpha_function: alpha(c) (default: ``make_alpha_function()``, the authors').
    idle_takeover: with u_h = 0 and confidence > idle_threshold, alpha = 1; with u_h = 0 and lower
    confidence, alpha = 0 (the authors' rule). speed_m_s: the end-effector speed at ||u|| = 1.
    """
    h0, h1, h2 = u_h.tolist()
    takeover = False
    if confidence is None:
        alpha = 0.0
    elif idle_takeover and not (h0 or h1 or h2):
        takeover = confidence > idle_threshold
        alpha = 1.0 if takeover else 0.0
    else:
        alpha = float(alpha_function(confidence))
    # Eq. 3 and the cap on floats: on 3-vectors numpy's per-call overhead is most of the cost.
    r0, r1, r2 = u_r.tolist()
    keep = 1.0 - alpha
    u0, u1, u2 = keep * h0 + alpha * r0, keep * h1 + alpha * r1, keep * h2 + alpha * r2
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if n > 1.0:
        u0, u1, u2 = u0 / n, u1 / n, u2 / n
    u = np.array((u0, u1, u2))
    return Blend(alpha, u, np.array((u0 * speed_m_s, u1 * speed_m_s, u2 * speed_m_s)), takeover)
