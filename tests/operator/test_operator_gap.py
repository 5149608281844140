"""Steering through a gap the assistance pulls sideways in, and cutting a pause short when the arm drives off
(docs/simulated-participants.md section 3.2): ``steer_forward_ratio`` and ``pause_notice_m``, population fields,
0 (off) by default: off, the operator does what it did before them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from study.simulated import OperatorParams, SimulatedOperator, SubGoal, draw_params
from study.simulated.grasp import grasp
from study.simulated.population import Population
from study.worlds.gripper import GEN3_GRIPPER
from tests.support.operator_views import see
from vosa.joystick import ControlMode

TICK_S = 0.1
# Trust 0: no let-go probes; noise 1e-9 rad: the stick points where it decides.
STILL = OperatorParams(0.3, 1e-9, trust=0.0, skill=0.5, switch_pause_s=0.5)
# Deceptive grasping's layout: the can behind two decoys 11 cm either side of its lane.
CAN = np.array([0.72, 0.37, 0.05])
DECOYS = {"bottle": np.array([0.613, 0.258, 0.116]), "box": np.array([0.613, 0.482, 0.071])}


def _operator(params: OperatorParams, goal: SubGoal) -> SimulatedOperator:
    op = SimulatedOperator(params, 1, GEN3_GRIPPER)
    op.begin_attempt([goal], "k")
    return op


def _counter_steer(ratio: float) -> np.ndarray:
    """Its stick going +x against a strong pull toward +y (the assistance dragging it at a decoy)."""
    op = _operator(dataclasses.replace(STILL, steer_forward_ratio=ratio), SubGoal("can"))
    return op.trust.counter_steer(np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]), ControlMode.XY)


def test_off_its_counter_steer_against_a_strong_pull_is_mostly_sideways() -> None:
    stick = _counter_steer(0.0)
    assert stick[1] < 0.0 and abs(stick[1]) > 1.5 * stick[0]


@pytest.mark.parametrize("ratio", [1.0, 2.0])
def test_on_it_leans_against_the_pull_and_keeps_going(ratio: float) -> None:
    stick = _counter_steer(ratio)
    assert stick[1] < 0.0  # still against the pull
    assert stick[0] == pytest.approx(ratio * abs(stick[1]))  # but never more across than it allows
    assert float(np.linalg.norm(stick)) == pytest.approx(1.0)


def _keeping_off_the_box(ratio: float, backing: bool = False) -> np.ndarray:
    """Between the decoys, 2 cm off its lane toward the box (closer than its keep-off margin): its stick.
    backing: it was backing out from a finger against its object when the box came that close."""
    op = _operator(dataclasses.replace(STILL, steer_forward_ratio=ratio), SubGoal("can", half_width_m=0.03))
    op.motion.backing = backing
    objects = {"can": CAN, **DECOYS}
    ee = np.array([0.60, 0.39, 0.05])
    snap = None
    for i in range(6):
        snap = see(op, i * TICK_S, ee, objects)
    assert snap is not None and op.stick.mode is ControlMode.XY
    grasp(op, op.progress.goal, snap)
    return op.stick.last_command.copy()


def test_off_it_keeps_off_a_neighbour_by_moving_sideways_alone() -> None:
    command = _keeping_off_the_box(0.0)
    assert command[1] < -0.99 and abs(command[0]) < 1e-6


def test_on_it_slides_past_the_neighbour_toward_its_object() -> None:
    command = _keeping_off_the_box(1.0)
    assert command[1] < -0.5 and command[0] == pytest.approx(abs(command[1]))


def test_on_it_does_not_slide_forward_past_the_neighbour_while_it_backs_out() -> None:
    """Backing out, it keeps off sideways alone: a forward slide would push the finger back into its object
    (practice 4's P08 in make pilot, seed 0: 170 s of backing out and sliding back in, the time limit)."""
    command = _keeping_off_the_box(1.0, backing=True)
    assert command[1] < -0.99 and abs(command[0]) < 1e-6


def _pausing_while_the_arm_drives_for_a_decoy(notice_m: float) -> np.ndarray:
    """Its hand off the stick for a pause (a glance), the arm moving at 5 cm/s along +x from (0.5, 0, 0.1) for
    1.3 s straight at a decoy 5 cm ahead, its can ahead and to the left: its stick at the next tick."""
    op = _operator(dataclasses.replace(STILL, pause_notice_m=notice_m), SubGoal("can", half_width_m=0.03))
    objects = {"can": np.array([0.65, 0.12, 0.05]), "decoy": np.array([0.62, 0.0, 0.07])}
    for i in range(14):
        t = i * TICK_S
        see(op, t, np.array([0.5 + 0.05 * t, 0.0, 0.1]), objects)
    op.clock.first = 0.0
    op.stick.hold_until = 5.0  # the pause goes on well beyond this tick
    op.read(1.3)
    return op.stick.last_command.copy()


def test_off_it_sits_out_its_pause_while_the_arm_drives_for_a_decoy() -> None:
    assert not np.any(_pausing_while_the_arm_drives_for_a_decoy(0.0))


def test_on_it_takes_the_stick_again_when_the_arm_drives_for_a_decoy() -> None:
    assert np.any(_pausing_while_the_arm_drives_for_a_decoy(0.1))


def test_the_gap_fields_are_off_by_default_and_not_draws() -> None:
    default = draw_params(0, "P01")
    assert default.steer_forward_ratio == 0.0 and default.pause_notice_m == 0.0
    on = draw_params(0, "P01", Population.from_mapping({"steer_forward_ratio": 1.0, "pause_notice_m": 0.1}, "f"))
    assert dataclasses.replace(on, steer_forward_ratio=0.0, pause_notice_m=0.0) == default
