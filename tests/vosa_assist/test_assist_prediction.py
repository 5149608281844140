"""Eq. 1-2 at exact points: directions, confidences for aligned / orthogonal / opposed input, the argmax."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vosa.prediction import confidences, distance_for_confidence, predict, robot_directions

X0 = np.zeros(3)


def test_robot_directions_are_unit_vectors_to_each_goal_and_zero_within_two_cm() -> None:
    goals = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.015, 0.0, 0.0], [0.3, 0.4, 0.0]])
    directions, distances = robot_directions(goals, X0)
    np.testing.assert_allclose(distances, [1.0, 2.0, 0.015, 0.5])
    np.testing.assert_allclose(directions, [[1, 0, 0], [0, 0, 1], [0, 0, 0], [0.6, 0.8, 0]])


def test_stop_radius_is_configurable_and_inclusive_of_the_goal_itself() -> None:
    goals = np.array([[0.05, 0.0, 0.0]])
    assert np.all(robot_directions(goals, X0, stop_radius_m=0.06)[0] == 0.0)
    np.testing.assert_allclose(robot_directions(goals, X0, stop_radius_m=0.04)[0], [[1.0, 0.0, 0.0]])
    assert np.all(robot_directions(np.zeros((1, 3)), X0)[0] == 0.0)  # x on the goal: no NaN


@pytest.mark.parametrize(
    ("u_h", "expected"),
    [
        ((1.0, 0.0, 0.0), 0.3 + 0.7 * math.exp(-1.0)),  # aligned: 0.5575
        ((0.0, 1.0, 0.0), 0.7 * math.exp(-1.0)),  # orthogonal: 0.2575
        ((-1.0, 0.0, 0.0), 0.0),  # opposed: -0.0425 clipped to 0
        ((0.0, 0.0, 0.0), 0.7 * math.exp(-1.0)),  # no input yet: proximity only
    ],
)
def test_confidence_at_one_metre(u_h: tuple[float, float, float], expected: float) -> None:
    p = predict(np.array([[1.0, 0.0, 0.0]]), X0, np.array(u_h))
    assert p.confidences[0] == pytest.approx(expected, abs=1e-12)


def test_confidence_grows_as_the_end_effector_closes_in() -> None:
    u_h = np.array([1.0, 0.0, 0.0])
    near = predict(np.array([[0.1, 0.0, 0.0]]), X0, u_h).confidence
    assert near == pytest.approx(0.3 + 0.7 * math.exp(-0.1))  # 0.9334
    # Within the stop radius the direction term vanishes: only proximity counts.
    at_goal = predict(np.array([[0.01, 0.0, 0.0]]), X0, u_h).confidence
    assert at_goal == pytest.approx(0.7 * math.exp(-0.01))


def test_clip_bounds_are_configurable() -> None:
    goals = np.array([[0.1, 0.0, 0.0]])
    p = predict(goals, X0, np.array([1.0, 0.0, 0.0]), clip=(0.0, 0.8))
    assert p.confidence == pytest.approx(0.8)
    c = confidences(np.array([1.0, 0, 0]), np.array([[1.0, 0, 0]]), np.array([5.0]), clip=(0.35, 1.0))
    assert c[0] == pytest.approx(0.35)


def test_weights_are_configurable() -> None:
    p = predict(np.array([[1.0, 0.0, 0.0]]), X0, np.array([1.0, 0.0, 0.0]), w1=0.5, w2=0.5)
    assert p.confidence == pytest.approx(0.5 + 0.5 * math.exp(-1.0))


def test_argmax_picks_the_goal_the_human_points_at_and_reports_every_confidence() -> None:
    goals = np.array([[0.5, 0.3, 0.0], [0.5, -0.3, 0.0], [-0.5, 0.0, 0.0]])
    ee = np.array([0.0, 0.0, 0.0])
    u_h = np.array([0.5, -0.3, 0.0]) / np.linalg.norm([0.5, -0.3, 0.0])
    p = predict(goals, ee, u_h)
    assert p.index == 1
    np.testing.assert_allclose(p.goal, goals[1])
    np.testing.assert_allclose(p.u_r, u_h)
    assert p.confidences.shape == (3,)
    d = np.linalg.norm(goals, axis=1)
    dirs = goals / d[:, None]
    np.testing.assert_allclose(p.confidences, np.clip(0.3 * dirs @ u_h + 0.7 * np.exp(-d), 0, 1))
    assert p.confidence == pytest.approx(p.confidences.max())


def test_no_goals_gives_no_prediction() -> None:
    p = predict(np.zeros((0, 3)), X0, np.array([1.0, 0.0, 0.0]))
    assert p.index is None and p.goal is None and p.confidence == 0.0
    assert p.confidences.shape == (0,) and np.all(p.u_r == 0.0)


def test_distance_for_confidence_matches_the_authors_figures() -> None:
    # design 7.2: aligned input, alpha > 0 under ~1.95 m, capped under ~0.56 m; orthogonal ~0.56 m.
    assert distance_for_confidence(0.4, 1.0) == pytest.approx(1.946, abs=1e-3)
    assert distance_for_confidence(0.7, 1.0) == pytest.approx(0.560, abs=1e-3)
    assert distance_for_confidence(0.4, 0.0) == pytest.approx(0.560, abs=1e-3)
    d = distance_for_confidence(0.4, 1.0)
    assert predict(np.array([[d, 0.0, 0.0]]), X0, np.array([1.0, 0, 0])).confidence == pytest.approx(0.4)
    assert distance_for_confidence(0.2, 1.0) == math.inf
    assert distance_for_confidence(1.0, 0.0) == 0.0


def test_the_fused_scalar_path_and_the_vectorised_functions_agree() -> None:
    from vosa.prediction import SCALAR_MAX_GOALS

    rng = np.random.default_rng(3)
    goals = rng.uniform(-1, 1, size=(SCALAR_MAX_GOALS + 8, 3))
    goals[5] = [0.01, 0.0, 0.0]  # inside the stop radius
    u_h = np.array([0.0, 0.6, 0.8])
    for k in (1, 10, SCALAR_MAX_GOALS, SCALAR_MAX_GOALS + 8):  # the last one runs the vectorised path
        p = predict(goals[:k], X0, u_h, clip=(0.1, 0.9))
        directions, distances = robot_directions(goals[:k], X0)
        c = confidences(u_h, directions, distances, clip=(0.1, 0.9))
        np.testing.assert_allclose(p.confidences, c, rtol=1e-12)
        np.testing.assert_allclose(p.directions, directions, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(p.distances, distances, rtol=1e-12)
        assert p.index == int(np.argmax(c)) and p.confidence == pytest.approx(c.max())
        np.testing.assert_allclose(p.u_r, directions[p.index])
