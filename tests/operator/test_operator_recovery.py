"""The simulated participant's recovery rules (study.simulated.recovery) and its one way to change stage."""

from __future__ import annotations

import numpy as np
import pytest

from study.simulated import OperatorParams, SimulatedOperator, SubGoal, recovery
from study.simulated.stages import Stage, change_stage
from study.simulated.view import Snapshot
from study.worlds.gripper import GEN3_GRIPPER
from vosa.joystick import XBOX360_LAYOUT


def _operator() -> SimulatedOperator:
    op = SimulatedOperator(OperatorParams(0.3, 1e-9, trust=0.5, skill=0.5, switch_pause_s=0.5), 1, GEN3_GRIPPER)
    op.begin_attempt([SubGoal("can", np.array([0.6, 0.0, 0.1]))], "k")
    return op


def _snap(t: float, closed: bool) -> Snapshot:
    return Snapshot(t, np.array([0.5, 0.0, 0.1]), closed, False, {}, np.zeros(3))


def test_the_failed_grasp_and_slip_checks_use_their_named_thresholds() -> None:
    rise = recovery.LIFT_CHECK_M + 0.01
    assert not recovery.grasp_failed(recovery.LIFT_CHECK_M, 0.0)  # not risen far enough to judge yet
    assert recovery.grasp_failed(rise, 0.99 * recovery.CAME_ALONG_FRACTION * rise)
    assert not recovery.grasp_failed(rise, 1.01 * recovery.CAME_ALONG_FRACTION * rise)
    offset = np.array([0.0, 0.0, 0.02])
    pos = np.array([0.6, 0.0, 0.1])
    assert not recovery.slipped(pos + offset + [0.0, 0.99 * recovery.SLIP_M, 0.0], pos, offset)
    assert recovery.slipped(pos + offset + [0.0, 1.01 * recovery.SLIP_M, 0.0], pos, offset)


def test_placed_needs_the_radius_fraction_and_the_height() -> None:
    goal = SubGoal("can", np.array([0.6, 0.0, 0.1]), place_radius_m=0.03)
    edge = recovery.PLACED_FRACTION * 0.03
    assert recovery.placed(goal, np.array([0.6 + 0.99 * edge, 0.0, 0.1]))
    assert not recovery.placed(goal, np.array([0.6 + 1.01 * edge, 0.0, 0.1]))
    assert not recovery.placed(goal, np.array([0.6, 0.0, 0.1 - 1.01 * recovery.PLACED_Z_M]))  # it fell off


def test_a_finger_against_the_object_is_what_it_sees_beyond_the_room() -> None:
    room = 0.01
    assert not recovery.finger_against(False, False, 1.0, room)  # fingertips not past the face yet
    assert not recovery.finger_against(True, False, room + 0.99 * recovery.FINGER_ON_FACE_M, room)
    assert recovery.finger_against(True, False, room + 1.01 * recovery.FINGER_ON_FACE_M, room)
    assert recovery.finger_against(True, True, 0.0, room)  # backing out goes on until it is clear


@pytest.mark.parametrize(("stage", "closed", "trigger"), [(Stage.CLOSING, True, "lt"), (Stage.OPENING, False, "rt"),
                                                          (Stage.OPENING_RETRY, False, "rt")])
def test_the_one_wait_for_the_gripper_presses_again_when_it_did_not_take(stage: Stage, closed: bool,
                                                                        trigger: str) -> None:
    op = _operator()
    op.clock.now = 1.0
    change_stage(op, stage)
    op.clock.now = 1.0 + recovery.GRIPPER_RETRY_S + 0.3 - 0.05
    state = recovery.wait_for_gripper(op, _snap(1.1, not closed), closed=closed)
    assert state is not None and state.axes[XBOX360_LAYOUT.axis_left_trigger] < 0.5  # still waiting, nothing pressed
    op.clock.now = 1.0 + recovery.GRIPPER_RETRY_S + 0.3 + 0.05
    state = recovery.wait_for_gripper(op, _snap(1.1, not closed), closed=closed)
    axis = XBOX360_LAYOUT.axis_left_trigger if trigger == "lt" else XBOX360_LAYOUT.axis_right_trigger
    assert state is not None and state.axes[axis] > 0.5
    assert op.progress.since == op.clock.now  # the wait runs from the new press
    # Once the delayed view shows the gripper as the press wanted it (since the press), the wait is over.
    assert recovery.wait_for_gripper(op, _snap(op.clock.now, closed), closed=closed) is None
    assert recovery.wait_for_gripper(op, _snap(op.clock.now - 0.5, closed), closed=closed) is not None


def test_a_stage_that_waits_for_the_gripper_keeps_the_hands_and_the_judgement() -> None:
    op = _operator()
    op.trust.released, op.motion.lined_up = True, True
    judgement = op.motion.judgement.copy()
    change_stage(op, Stage.CLOSING)
    assert op.progress.stage is Stage.CLOSING and op.trust.released and op.motion.lined_up
    np.testing.assert_array_equal(op.motion.judgement, judgement)
    change_stage(op, Stage.LIFT)  # a new motion: hands back on, a fresh look at the target
    assert not op.trust.released and not op.motion.lined_up
    assert not np.array_equal(op.motion.judgement, judgement)


def test_every_fight_starts_in_start_fight() -> None:
    op = _operator()
    belief = op.trust.belief
    op.trust.start_fight(pulled=True)
    op.trust.start_fight(pulled=True)  # the same fight goes on: one episode, its trust dropped once
    assert (op.counts["fight_episodes"], op.counts["fight_ticks"]) == (1, 2)
    assert op.trust.belief == pytest.approx(belief * 0.85)
    op.trust.fighting = False
    op.trust.let_go(op.clock.now)
    op.trust.take_over()  # taking the stick back from a robot it let drive: a fight, the probe failed
    assert (op.counts["fight_episodes"], op.counts["fight_ticks"]) == (2, 3)
    assert not op.trust.released and op.trust.belief == pytest.approx(belief * 0.85 * 0.7)
