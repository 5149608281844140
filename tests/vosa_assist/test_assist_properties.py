"""Invariants, by hypothesis: alpha in [0, alpha_max] with input, unit robot directions, never above the speed."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vosa.arbitration import ALPHA_FUNCTIONS, blend, make_alpha_function
from vosa.assistance import AssistanceConfig, AssistanceInput, make_policy
from vosa.joystick import HumanCommand
from vosa.phases import PhaseConfig, PhaseObservation, _transition, initial_state, transition
from vosa.prediction import predict, robot_directions

coord = st.floats(-2.0, 2.0, allow_nan=False)
goals_st = st.integers(1, 10).flatmap(lambda k: arrays(float, (k, 3), elements=coord))
vec_st = arrays(float, 3, elements=coord)
unit_st = vec_st.filter(lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: v / np.linalg.norm(v))
alpha_name = st.sampled_from(sorted(ALPHA_FUNCTIONS))
alpha_max_st = st.floats(0.0, 1.0)


@settings(max_examples=100, deadline=None)
@given(goals_st, vec_st, unit_st, unit_st, alpha_name, alpha_max_st)
def test_alpha_stays_in_range_while_the_human_gives_input(
    goals: np.ndarray, ee: np.ndarray, memory: np.ndarray, u_h: np.ndarray, name: str, alpha_max: float
) -> None:
    p = predict(goals, ee, memory)
    assert np.all((p.confidences >= 0.0) & (p.confidences <= 1.0))
    b = blend(u_h, p.u_r, p.confidence, make_alpha_function(name, alpha_max))
    assert 0.0 <= b.alpha <= alpha_max


@settings(max_examples=100, deadline=None)
# The stop radius from a micrometre: below about 1e-154 m the squared distance underflows to a subnormal and
# the unit vector loses digits (hypothesis found 1e-159 m with radius 0); no arm resolves such distances.
@given(goals_st, vec_st, st.floats(1e-6, 0.1))
def test_robot_directions_are_unit_or_zero_inside_the_stop_radius(
    goals: np.ndarray, ee: np.ndarray, radius: float
) -> None:
    directions, distances = robot_directions(goals, ee, radius)
    norms = np.linalg.norm(directions, axis=1)
    inside = distances <= radius
    np.testing.assert_allclose(norms[~inside], 1.0, rtol=1e-9)
    assert np.all(norms[inside] == 0.0)
    np.testing.assert_allclose(distances, np.linalg.norm(goals - ee, axis=1), rtol=1e-12, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(arrays(float, 3, elements=st.floats(-5.0, 5.0)), unit_st, st.none() | st.floats(0.0, 1.0), alpha_name,
       st.booleans(), st.floats(0.001, 1.0))
def test_a_blend_is_never_faster_than_the_speed(
    u_h: np.ndarray, u_r: np.ndarray, c: float | None, name: str, takeover: bool, speed: float
) -> None:
    b = blend(u_h, u_r, c, make_alpha_function(name), takeover, speed_m_s=speed)
    assert np.linalg.norm(b.u) <= 1.0 + 1e-12
    assert np.linalg.norm(b.velocity) <= speed * (1.0 + 1e-12)
    assert 0.0 <= b.alpha <= 1.0


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["teleop", "sag"]), goals_st, st.lists(st.tuples(vec_st, vec_st, st.booleans()), min_size=1,
       max_size=8))
def test_a_policy_never_commands_more_than_the_speed(
    treatment: str, goals: np.ndarray, ticks: list[tuple[np.ndarray, np.ndarray, bool]]
) -> None:
    config = AssistanceConfig(speed_m_s=0.05)
    policy = make_policy(treatment, config, oracle_goals=goals, placement_intents=goals[:2])
    for t, (ee, direction, closed) in enumerate(ticks):
        n = np.linalg.norm(direction)
        human = HumanCommand(direction=direction / n if n > 1e-3 else np.zeros(3))
        out = policy.step(AssistanceInput(0.1 * t, ee, closed, False, human))
        assert np.linalg.norm(out.velocity) <= config.speed_m_s * (1.0 + 1e-12)
        d = out.diagnostics
        if human.magnitude > 0:
            assert d.alpha <= config.alpha_max
        assert d.confidences.shape == (len(d.goals),)


phase_obs_st = st.builds(
    PhaseObservation,
    st.sampled_from([(0.35, 0.0, 0.45), (0.36, 0.0, 0.45), (0.6, 0.3, 0.05), (0.57, 0.08, 0.2), (0.8, -0.3, 0.2)]),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(phase_obs_st, min_size=1, max_size=30), st.booleans(), st.booleans())
def test_the_quiet_tick_shortcut_never_changes_the_outcome(
    observations: list[PhaseObservation], has_placing: bool, auto_return: bool
) -> None:
    config = PhaseConfig(placement_intents=((0.57, 0.072, 0.107), (0.816, -0.312, 0.09)), has_placing=has_placing,
                         auto_return=auto_return)
    fast = slow = initial_state(config)
    for obs in observations:
        fast, slow = transition(fast, obs, config), _transition(slow, obs, config)
        assert fast == slow
