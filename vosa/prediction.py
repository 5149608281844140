"""Intent prediction (paper eq. 1-2, design 1.3): which goal is the human heading for, and how sure are we.

For every candidate goal g (an object in the grasping phase, a placement intent in the placing phase) the
robot's action is the unit step towards it, eq. 1, and its confidence combines the agreement of the human's
direction with that step and the proximity of the end effector, eq. 2. The predicted goal is the argmax.

Everything is in the robot's base frame, metres; directions are unitless (unit length or zero). The functions
are vectorised over goals and avoid per-call overheads, since they run every control tick (10-30 Hz) next to
the rest of the loop: a tick of prediction + arbitration for 10 goals costs well under 50 microseconds
(``benchmarks/bench_assistance.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vosa.arrays import FloatArray

W1 = 0.3
W2 = 0.7
STOP_RADIUS_M = 0.02
CONFIDENCE_CLIP = (0.0, 1.0)
# Above this many goals ``predict`` switches from fused float arithmetic to the vectorised numpy functions.
SCALAR_MAX_GOALS = 32

_EMPTY_GOALS = np.zeros((0, 3))
_EMPTY_VALUES = np.zeros(0)
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


@dataclass(frozen=True, eq=False)
class Prediction:
    """The prediction of one tick.

    index: the predicted goal's row in ``goals`` (None when there are no goals). goal: (3,) metres, base
    frame, or None. confidence: c of the predicted goal (0 when there are none). confidences: (K,) c(g) for
    every goal, after clipping. directions: (K, 3) u_r,g, unit or zero. distances: (K,) ||g - x||, metres.
    u_r: (3,) the robot's direction, u_r,g of the predicted goal (zero when there are none or when within
    the stop radius of it).
    """

    index: int | None
    goal: FloatArray | None
    confidence: float
    confidences: FloatArray
    directions: FloatArray
    distances: FloatArray
    u_r: FloatArray


def robot_directions(
    goals: FloatArray, ee_position: FloatArray, stop_radius_m: float = STOP_RADIUS_M
) -> tuple[FloatArray, FloatArray]:
    """Paper eq. 1: u_r,g = (g - x) / ||g - x|| for every goal, and the distances d(g) = ||g - x||.

    goals: (K, 3) metres, base frame. ee_position: x, (3,) metres, base frame. stop_radius_m: within this
    distance of a goal its direction is zero (the authors' 0.02 m), so the robot settles on the goal instead
    of oscillating around it. Returns (directions (K, 3), unit or zero; distances (K,), metres).
    """
    diff = goals - ee_position
    distances = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    # Dividing by +inf zeroes the goals inside the stop radius without a masked copy.
    divisor = np.where(distances > stop_radius_m, distances, np.inf)
    return diff / divisor[:, None], distances


def confidences(
    u_h: FloatArray,
    directions: FloatArray,
    distances: FloatArray,
    w1: float = W1,
    w2: float = W2,
    clip: tuple[float, float] = CONFIDENCE_CLIP,
) -> FloatArray:
    """Paper eq. 2: c(g) = w1 (u_h . u_r,g) + w2 exp(-d(g)), clipped to ``clip``.

    u_h: (3,) the last non-zero human direction (unit with the default joystick normalisation; zero before
    the first input and after every gripper open/close, so only proximity counts then). directions: (K, 3)
    from eq. 1. distances: (K,) metres (the exponent takes metres as they are, as the paper does).
    w1, w2: the weights (the paper's 0.3, 0.7). clip: (low, high) bounds, (0, 1) by default; the authors
    used (0, 0.8) in deceptive grasping. Returns (K,) confidences.
    """
    c = w1 * (directions @ u_h) + w2 * np.exp(-distances)
    return np.clip(c, clip[0], clip[1], out=c)


def predict(
    goals: FloatArray,
    ee_position: FloatArray,
    u_h: FloatArray,
    w1: float = W1,
    w2: float = W2,
    clip: tuple[float, float] = CONFIDENCE_CLIP,
    stop_radius_m: float = STOP_RADIUS_M,
) -> Prediction:
    """Eq. 1-2 and the argmax: the predicted goal, its confidence and direction, and every goal's confidence.

    goals: (K, 3) metres, base frame (K may be 0). ee_position: (3,) metres. u_h: (3,) the last non-zero
    human direction (the caller keeps it). Ties go to the first goal.

    Up to ``SCALAR_MAX_GOALS`` goals the equations run fused on Python floats: for a handful of goals each
    numpy call's fixed overhead (about a microsecond) costs more than the arithmetic, and this path is about
    twice as fast as ``robot_directions`` + ``confidences``; beyond that the vectorised functions run. Both
    give the same numbers (tested).
    """
    k = len(goals)
    if k == 0:
        return Prediction(None, None, 0.0, _EMPTY_VALUES, _EMPTY_GOALS, _EMPTY_VALUES, _ZERO3)
    if k > SCALAR_MAX_GOALS:
        directions, distances = robot_directions(goals, ee_position, stop_radius_m)
        c = confidences(u_h, directions, distances, w1, w2, clip)
        index = int(c.argmax())
        return Prediction(index, goals[index], float(c[index]), c, directions, distances, directions[index])
    x0, x1, x2 = ee_position.tolist()
    h0, h1, h2 = u_h.tolist()
    lo, hi = clip
    exp, sqrt = math.exp, math.sqrt
    cs: list[float] = []
    dirs: list[tuple[float, float, float]] = []
    ds: list[float] = []
    best, best_c = 0, -math.inf
    for i, (g0, g1, g2) in enumerate(goals.tolist()):
        a, b, e = g0 - x0, g1 - x1, g2 - x2
        d = sqrt(a * a + b * b + e * e)
        if d > stop_radius_m:
            a, b, e = a / d, b / d, e / d
        else:
            a = b = e = 0.0
        conf = w1 * (a * h0 + b * h1 + e * h2) + w2 * exp(-d)
        conf = lo if conf < lo else (hi if conf > hi else conf)
        if conf > best_c:
            best, best_c = i, conf
        cs.append(conf)
        dirs.append((a, b, e))
        ds.append(d)
    directions = np.array(dirs)
    return Prediction(best, goals[best], best_c, np.array(cs), directions, np.array(ds), directions[best])


def distance_for_confidence(confidence: float, agreement: float = 1.0, w1: float = W1, w2: float = W2) -> float:
    """Inverse of eq. 2: the distance (metres) at which c = ``confidence`` for a given u_h . u_r.

    Useful to reason about where assistance starts: with the authors' weights and aligned input (agreement
    1), c reaches 0.4 at about 1.95 m and 0.7 at about 0.56 m; with orthogonal input (agreement 0) it reaches
    0.4 at about 0.56 m. Returns +inf when c is reached at any distance, 0 when never.
    """
    rest = (confidence - w1 * agreement) / w2
    if rest <= 0.0:
        return math.inf
    if rest >= 1.0:
        return 0.0
    return -math.log(rest)
