"""Attentional lapses (docs/simulated-participants.md section 3.3): at a stop it judges due, with
``lapse_probability`` its eyes are elsewhere and its hand keeps the push on for a lognormal lapse, drawn from a
stream of its own. Off (probability 0, the default) it never lapses and draws nothing, so everything else is
as before; a lapse of a couple of seconds drives the open gripper on into the object, and the physics decides."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from study.errors import ConfigError
from study.simulated import OperatorParams, SimulatedOperator, SubGoal, draw_params, grasp
from study.simulated.population import Population, stable_seed
from study.simulated.stages import Stage
from study.simulated.stick import LAPSE_LOG_SD, LAPSE_MAX_S
from study.simulated.view import Snapshot
from tests.support.operator_views import can_operator, see
from vosa.joystick import ControlMode

TICK_S = 0.1
# Trust 0: no let-go probes (their rate is proportional to the belief), so every tick is the stick's own choice.
STILL = OperatorParams(0.3, 1e-9, trust=0.0, skill=0.5, switch_pause_s=0.5)
FORWARD = np.array([1.0, 0.0, 0.0])
EE = np.array([0.5, 0.0, 0.1])


def _see(op: SimulatedOperator, t: float) -> Snapshot:
    """The arm standing at EE with no object on the table (the grasp then waits: a neutral stick)."""
    return see(op, t, EE, {})


def _tap(op: SimulatedOperator, t: float) -> bool:
    """At ``t`` a fine-positioning tap 5 mm short of its target; whether the stick was pushed forward."""
    snap = _see(op, t)
    state = op.trust.move(FORWARD, ControlMode.XY, 0.005, EE + 0.005 * FORWARD, snap, -10.0, None)
    return abs(state.axes[1]) > 0.5


def _expected_lapse_s(median_s: float) -> float:
    """The length of the attempt's first lapse, drawn as ``Stick.lapse`` draws it from the attempt's own stream."""
    rng = np.random.default_rng(stable_seed("operator-lapse", 1, "k"))
    rng.random()
    return min(LAPSE_MAX_S, median_s * math.exp(LAPSE_LOG_SD * float(rng.standard_normal())))


def test_a_lapse_keeps_the_tap_pushing_for_its_drawn_length() -> None:
    op = can_operator(dataclasses.replace(STILL, lapse_probability=1.0, lapse_median_s=2.0))
    for i in range(-10, 0):
        _see(op, i * TICK_S)  # a second of view before the tap: what it acts on is a reaction time old
    assert _tap(op, 0.0)
    length_s = _expected_lapse_s(2.0)
    assert op.stick.lapses == 1 and op.stick.overshoot_until == pytest.approx(length_s)
    pushed = []
    for i in range(1, 80):
        t = i * TICK_S
        _see(op, t)
        pushed.append((t, abs(op.read(t).axes[1]) > 0.5))
    # Forward (stick y) every tick of the lapse, no look after the tap; then it sees there is nothing to grasp.
    assert all(p for t, p in pushed if t < length_s - 1e-9)
    assert not any(p for t, p in pushed if t > length_s + 1e-9)
    assert op.counts["active_ticks"] == 1 + sum(p for _, p in pushed)


def test_off_it_never_lapses_and_draws_nothing() -> None:
    op = can_operator(STILL)
    assert op.stick.lapse_rng is None  # no stream is even made
    state_before = op.rng.bit_generator.state
    op_on = can_operator(dataclasses.replace(STILL, lapse_probability=1.0))
    for i in range(40):
        t = i * TICK_S * 10
        _tap(op, t)
        assert op.stick.hold_until == pytest.approx(t + op.params.look_s)  # a tap, then a look, every time
        assert not op.stick.lapse()
    assert op.stick.lapses == 0
    # On, its lapses come from their own stream: the person's noise stream moves exactly as off.
    _tap(op_on, 0.0)
    op_off = can_operator(STILL)
    _tap(op_off, 0.0)
    assert op_on.stick.lapses == 1
    assert op_on.rng.bit_generator.state == op_off.rng.bit_generator.state != state_before


def test_at_probability_1_every_stop_with_a_push_is_a_lapse_and_none_without_one() -> None:
    op = can_operator(dataclasses.replace(STILL, lapse_probability=1.0, lapse_median_s=1.0))
    stick = op.stick
    for i in range(50):
        op.clock.now = float(i)
        stick.push(FORWARD, ControlMode.XY)
        assert stick.lapse()
        assert 0.0 < stick.overshoot_until - op.clock.now <= LAPSE_MAX_S
        assert np.array_equal(stick.overshoot_dir, stick.last_command)
    stick.neutral()
    assert not stick.lapse() and stick.lapses == 50  # its hand off, there is no push to keep


def test_the_lapse_fields_are_population_constants_in_their_ranges() -> None:
    default = draw_params(0, "P01")
    assert default.lapse_probability == 0.0
    pop = Population.from_mapping({"lapse_probability": 0.05, "lapse_median_s": 1.5}, "f.toml")
    on = draw_params(0, "P01", pop)
    assert (on.lapse_probability, on.lapse_median_s) == (0.05, 1.5)
    # The same person otherwise: the lapse fields are not draws.
    assert dataclasses.replace(on, lapse_probability=0.0, lapse_median_s=1.0) == default
    assert Population.from_mapping({"lapse_probability": 0.0}, "f.toml").lapse_probability == 0.0
    for name, value, expected in [("lapse_probability", 1.0, "a number >= 0 and < 1"),
                                  ("lapse_probability", -0.1, "a number >= 0 and < 1"),
                                  ("lapse_median_s", 0.0, "a number > 0")]:
        with pytest.raises(ConfigError) as err:
            Population.from_mapping({name: value}, "f.toml")
        assert str(err.value) == f"f.toml: population.{name}: expected {expected}, got {value!r}"


@pytest.mark.parametrize("probability", [0.0, 1.0])
def test_at_its_judged_grasp_a_lapse_pushes_on_into_the_object_instead_of_closing(probability: float) -> None:
    """Pushing forward, the can between its pads and the tool at the can's centre: off, it closes (LT); in a
    lapse it keeps pushing forward and stays in the grasp, the gripper going on into the can."""
    op = can_operator(dataclasses.replace(STILL, lapse_probability=probability))
    op.motion.judgement = np.zeros(3)  # no judgement error: the tool is where it means to close
    can = np.array([0.6, 0.0, 0.05])
    goal = SubGoal("can", None, half_width_m=0.033, half_height_m=0.05)
    for i in range(-10, 1):
        op.clock.now = i * TICK_S
        op.stick.push(FORWARD, ControlMode.XY)
        snap = Snapshot(op.clock.now, can.copy(), False, False, {"can": can}, op.stick.last_command.copy())
        op.view.add(snap)
    state = grasp.grasp(op, goal, snap)
    closing = state.axes[op.layout.axis_left_trigger] > 0.5
    if probability == 0.0:
        assert closing and op.progress.stage is Stage.CLOSING and op.stick.lapses == 0
    else:
        assert not closing and op.progress.stage is Stage.GRASP and op.stick.lapses == 1
        assert state.axes[op.layout.axis_stick_y] * op.layout.x_sign > 0.5  # forward, along base +x
        assert op.stick.overshoot_until > op.clock.now
