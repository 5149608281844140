"""Carrying: lift, carry over the placement, lower, release, and wait for the robot's return.

LIFT: in the z mode to a carry height (the held object's bottom clear of the placement and of anything on the
way; a grasp-and-lift sub-goal ends at its lift). PLACE: B to the x-y mode, over the placement (a pedestal, or a
shelf slot entered from the front), B to the z mode, lower until the object rests (or stops going down:
contact), open (RT). OPENING: wait for the gripper to open. RETURN: wait for the robot's own return to the
sensing pose (the authors' back-off, then the joint move); if it does not start within a moment, press Y (what a
participant learns to do under Teleop; it is blind to the treatment, so it only reacts). What it does when the
grasp failed, the object slipped or was not placed is study.simulated.recovery's.

Units: metres, base frame (x forward, y left, z up); seconds.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from study.simulated import recovery
from study.simulated.grasp import ALIGN_M, DRIFT_LIMIT
from study.simulated.plan import SubGoal
from study.simulated.stages import Stage, change_stage, finish_subgoal, tolerances
from study.simulated.view import Snapshot
from vosa.arrays import all_finite, any_nonzero, norm
from vosa.joystick import ControlMode, JoystickState

if TYPE_CHECKING:
    from study.simulated.operator import SimulatedOperator

CLEARANCE_M = 0.04  # height above an object or placement it goes up to before moving horizontally
PATH_MARGIN_M = 0.09  # objects this close (horizontally) to the path it is about to sweep must be cleared
RISE_DISTANCE_M = 0.04  # this far (horizontally) from the target and not above it: go up before moving over
AHEAD_RADIUS_M = 0.06  # m: an object behind its path (moving away from it) is cleared only when this close
STALL_S = 0.5  # s pushing down with the object not going lower: it rests on something
STALL_STEP_M = 0.003  # m the held object must go lower to count as still going down
NEAR_HEIGHT_M = 0.03  # m above the placement within which (and within 2 x its x-y tolerance) it may see it rest
DANGER_BELOW_M = 0.02  # m: the tool less than this below the surface's release height, off target: rise first
RISE_TRIGGER_M = 0.01  # m above the release height below which, off target, it goes up first
CLEAR_TRIGGER_M = 0.02  # m below the clearance height of the path below which, far off, it goes up first


def lift(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """Lift in the z mode to the carry height (checking that the object came along), or to the sub-goal's
    lift for a grasp-and-lift step."""
    hold = op.hold
    pos = snap.objects.get(goal.object_name)
    if not snap.gripper_closed:
        return recovery.grasp_again(op, failed=False)  # the gripper opened (the robot's doing): start over
    rise = float(snap.ee[2]) - hold.grasp_ee_z
    if pos is not None and recovery.grasp_failed(rise, float(pos[2]) - hold.grasp_object_z):
        return recovery.open_to_grasp_again(op, failed=True)
    if pos is not None:
        hold.hold_offset = snap.ee - pos
    if goal.place_at is None:
        if rise >= goal.lift_m:
            finish_subgoal(op)
            return op.stick.neutral()
        return op.move(np.array([0.0, 0.0, 1.0]), ControlMode.Z, goal.lift_m - rise,
                       snap.ee + np.array([0.0, 0.0, goal.lift_m - rise]), snap)
    place_ee = np.asarray(goal.place_at, dtype=float) + hold.hold_offset
    clear = _clear_height(op, snap, snap.ee, place_ee, exclude=goal.object_name, below_tool=_below_tool(op))
    carry_z = max(hold.grasp_ee_z + goal.lift_m, float(place_ee[2]) + CLEARANCE_M, clear)
    if float(snap.ee[2]) >= carry_z - op.params.tolerance_z_m:
        change_stage(op, Stage.PLACE)
        return op.stick.neutral()
    ee = op.perceived_ee(snap)
    return op.move(np.array([0.0, 0.0, 1.0]), ControlMode.Z, carry_z - ee[2], place_ee, snap)


def place(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """Over the placement in x-y (rising first when the way is not clear), down in z, and open."""
    hold = op.hold
    pos = snap.objects.get(goal.object_name)
    if not snap.gripper_closed or pos is None:
        return recovery.grasp_again(op, failed=False)  # the gripper opened, or the object is gone: start over
    if recovery.slipped(snap.ee, pos, hold.hold_offset):
        return recovery.open_to_grasp_again(op, failed=True)  # it slipped out of the hand
    target = np.asarray(goal.place_at, dtype=float) + op.motion.judgement
    ee = op.perceived_ee(snap)
    obj = ee - hold.hold_offset  # where it believes the object is now
    err = target - obj
    exy, ez = norm(err[:2]), float(err[2])
    tol_xy, tol_z = tolerances(op)
    resting = _resting(op, pos, exy < 2.0 * tol_xy and ez < NEAR_HEIGHT_M)
    if exy < tol_xy and (abs(ez) < tol_z or resting):
        lapse = op.stick.lapse_push()
        if lapse is not None:
            return lapse  # its eyes elsewhere, its hand keeps pushing the held object on
        change_stage(op, Stage.OPENING)
        return op.stick.press(rt=True)
    if _update_xy_stage(op, exy, tol_xy, abs(ez) < tol_z):
        return op.stick.push(op.stick.overshoot_dir, op.stick.mode)
    tool_target = target + hold.hold_offset
    clear = _clear_height(op, snap, ee, tool_target, exclude=goal.object_name, below_tool=_below_tool(op))
    # The held object must not come down on the fixture's edge nor sweep into anything on the way.
    bottom_above_surface = float(ee[2] - tool_target[2])
    danger = exy > RISE_DISTANCE_M or (exy > max(ALIGN_M, tol_xy) and bottom_above_surface > -DANGER_BELOW_M)
    trigger = max(tool_target[2] + RISE_TRIGGER_M if danger else -math.inf,
                  clear - CLEAR_TRIGGER_M if exy > RISE_DISTANCE_M else -math.inf)
    up_to = max(tool_target[2] + CLEARANCE_M, clear)
    above = np.array([tool_target[0], tool_target[1], max(float(ee[2]), up_to)])
    if _needs_rise(op, float(ee[2]), trigger, up_to):
        if op.trust.released:
            op.trust.take_over()
        return op.move(np.array([0.0, 0.0, 1.0]), ControlMode.Z, up_to - ee[2], above, snap)
    if op.motion.xy_stage:
        return op.move(np.array([err[0], err[1], 0.0]), ControlMode.XY, exy, above, snap)
    return op.move(np.array([0.0, 0.0, ez]), ControlMode.Z, abs(ez), tool_target, snap)


def _update_xy_stage(op: SimulatedOperator, exy: float, tol_xy: float, z_done: bool) -> bool:
    """Lined up above the target ends the x-y stage; once in z, a larger drift brings it back, and so does
    a small one once the height is right (it then has to line up before it can close or open).

    At the judged arrival it sometimes holds the stick a moment too long (an overshoot; it then presses B all
    the same, and the switch's neutral stick ends it), or lapses (``Stick.lapse``): True when it lapsed, and
    keeps pushing this tick rather than switching."""
    motion, stick = op.motion, op.stick
    if motion.xy_stage:
        motion.xy_stage = exy >= tol_xy
        arrived = not motion.xy_stage and any_nonzero(stick.last_command[:2])
        if arrived and op.rng.random() < op.params.overshoot_probability:
            stick.overshoot_dir = stick.last_command.copy()
            stick.overshoot_until = op.clock.now + float(op.rng.uniform(0.1, 0.3))
        if arrived and stick.lapse():
            motion.xy_stage = True  # it has not seen itself arrive: after the lapse it judges x-y afresh
            return True
    elif exy > DRIFT_LIMIT * tol_xy or (z_done and exy >= tol_xy):
        motion.xy_stage = True
    return False


def _needs_rise(op: SimulatedOperator, z: float, trigger_z: float, up_to_z: float) -> bool:
    """Whether it must first go up before moving sideways (z: the tool's height, m): once below
    ``trigger_z`` (-inf: no need), until ``up_to_z`` (hysteresis)."""
    motion = op.motion
    if motion.rising:
        motion.rising = z < up_to_z - op.params.tolerance_z_m
    else:
        motion.rising = z < trigger_z
    if motion.rising:
        motion.xy_stage = True
    return motion.rising


def _below_tool(op: SimulatedOperator) -> float:
    """m: how far the held object's bottom hangs below the tool (it stood on the table when grasped)."""
    half_height = max(0.0, op.hold.grasp_object_z - op.table_h)
    return float(op.hold.hold_offset[2]) + half_height


def _clear_height(op: SimulatedOperator, snap: Snapshot, start: np.ndarray, end: np.ndarray, exclude: str,
                  below_tool: float) -> float:
    """m: the tool height at which what hangs ``below_tool`` under it passes CLEARANCE_M above every
    object (other than ``exclude``) near the straight horizontal path from ``start`` to ``end``.
    An upright object's top is judged from its centre: twice its height above the table."""
    a, b = np.asarray(start, dtype=float)[:2], np.asarray(end, dtype=float)[:2]
    ab = b - a
    length2 = float(ab.dot(ab))
    best = -math.inf
    for name, pos in snap.objects.items():
        if name == exclude or not all_finite(pos):
            continue
        raw = 0.0 if length2 < 1e-12 else float((pos[:2] - a).dot(ab) / length2)
        t = min(max(raw, 0.0), 1.0)
        gap = norm(pos[:2] - (a + t * ab))
        # Moving away from something behind it sweeps nothing into it, unless it is right beside it.
        if raw <= 0.0 and length2 >= 1e-12 and gap >= AHEAD_RADIUS_M:
            continue
        if gap < PATH_MARGIN_M:
            top = 2.0 * float(pos[2]) - op.table_h
            best = max(best, top + CLEARANCE_M + below_tool)
    return best


def _resting(op: SimulatedOperator, pos: np.ndarray, near: bool) -> bool:
    """True once the held object has stopped going down for STALL_S while it pushed down near the target."""
    motion, now = op.motion, op.clock.now
    if not near or op.stick.mode is not ControlMode.Z:
        motion.stall_z, motion.stall_since = math.inf, now
        return False
    z = float(pos[2])
    if z < motion.stall_z - STALL_STEP_M:
        motion.stall_z, motion.stall_since = z, now
        return False
    return now - motion.stall_since > STALL_S + op.params.reaction_time_s


def opening(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """Wait for the gripper to open, then for the robot's return."""
    waiting = recovery.wait_for_gripper(op, snap, closed=False)
    if waiting is not None:
        return waiting
    change_stage(op, Stage.RETURN)
    op.hold.open_time = op.clock.now
    op.hold.return_seen = False
    return op.stick.neutral()


def return_home(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """Hands off while the robot returns to the sensing pose (Y when it does not start); back there, check
    that the object was placed, else do the sub-goal again."""
    hold = op.hold
    if snap.homing and snap.time >= hold.open_time - 1e-9:
        hold.return_seen = True
        return op.stick.neutral()
    if hold.return_seen:
        pos = snap.objects.get(goal.object_name)
        if goal.place_at is not None and pos is not None and not recovery.placed(goal, pos):
            # Back at the sensing pose it sees the object did not end up where it should: do it again.
            return recovery.grasp_again(op, failed=True)
        finish_subgoal(op)
        return op.stick.neutral()
    if recovery.return_overdue(op.clock.now - max(hold.open_time, hold.last_home_press), op.params.reaction_time_s):
        hold.last_home_press = op.clock.now
        return op.stick.press(button=op.stick.layout.button_y)
    return op.stick.neutral()
