"""The grasp: the level grasp from the front, and the gripper stages that go with it.

GRASP: in the x-y mode to a line-up point in front of the object, its fingertips ``STANDOFF_M`` short of the
nearest front face in its lane (its own, or a neighbour's standing beside the lane: the two decoys in deceptive
grasping), level with the object in y; B to the z mode to the object's grasp height; B back to the x-y mode and
forward along x, one axis at a time (straight on, or a sideways nudge once off its lane by its tolerance, a
tolerance that narrows as the fingertips near the face), until the object stands between the pads; close (LT).
What it does when a finger touches or a neighbour is near is study.simulated.recovery's.
CLOSING: wait for the gripper to close, then LIFT. OPENING_RETRY: wait for it to open, then GRASP again.

Units: metres, base frame (x forward, y left, z up).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from study.simulated import recovery
from study.simulated.plan import SubGoal
from study.simulated.stages import Stage, change_stage, tolerances
from study.simulated.view import Snapshot
from vosa.arrays import all_finite, norm
from vosa.joystick import ControlMode, JoystickState

if TYPE_CHECKING:
    from study.simulated.operator import SimulatedOperator

ALIGN_M = 0.015  # m: lined up closer than this, its fingers (or the held object) may go below the target's top
DRIFT_LIMIT = 2.5  # horizontal drift (times its x-y tolerance) in the z mode that sends it back to the x-y mode
MIN_ROOM_M = 0.003  # m: the least room beside an object between the pads it judges it can work with
STANDOFF_M = 0.03  # m its fingertips stay in front of the nearest front face in its lane while it lines up
LANE_FUNNEL = 0.5  # m of sideways error it lets stand per m its fingertips still are from the object's face
ENTRY_M = 0.003  # m: fingertips this close to (or past) the object's front face are entering it
GRASP_DEPTH_TOL_M = 0.012  # m: the tool point this close to the object's centre along x is deep enough to close
LANE_MARGIN_M = 0.02  # m beyond the open gripper's outer faces within which a neighbour stands beside its lane
LANE_SLACK_M = 0.02  # m: this far off its lane beside a neighbour, it goes back to the line-up point to correct
FIGHT_HEIGHT_FRACTION = 0.5  # of an object's half height: the height error it accepts for a grasp while fighting


def grasp(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """The level grasp from the front: line up in front of the object (and of anything beside its lane) in
    the x-y mode, bring the fingers to its grasp height in the z mode, then forward in the x-y mode until
    it stands between the pads, and close. A finger against its side (not between the pads): back off."""
    pos = snap.objects.get(goal.object_name)
    if pos is None:
        return op.stick.neutral()  # not on the table (yet): wait for the roommate
    recovery.replan_if_moved(op, pos)
    motion = op.motion
    op.trust.passed_over = recovery.attractors_passed_over(op, snap, pos, goal.half_width_m)
    if snap.gripper_closed:
        # Closed on nothing from an earlier try or a leftover: open before approaching.
        return recovery.open_to_grasp_again(op, failed=False)
    target = pos + goal.grasp_offset + motion.judgement
    ee = op.perceived_ee(snap)
    err = target - ee
    ex, ey, ez = err.tolist()
    tol_xy, tol_z = tolerances(op)
    if op.trust.wary():
        # Fighting the robot, it settles for the pads anywhere across the middle part of the object.
        tol_z = max(tol_z, FIGHT_HEIGHT_FRACTION * goal.half_height_m)
    half = goal.half_width_m
    room = max(MIN_ROOM_M, op.gripper.half_opening_m - half)  # m either side of the object between the pads
    tol_y = max(MIN_ROOM_M, min(tol_xy, room))
    face_x = float(pos[0]) - half
    tips_x = float(ee[0]) + op.gripper.fingertip_reach_m
    inside = tips_x > face_x - ENTRY_M and float(ee[0]) < float(pos[0]) + half
    away = recovery.keep_off(snap.objects, ee, goal.object_name, op.gripper, op.table_h)
    if away is not None:
        return recovery.move_off(op, away, ee, snap, ahead=ex > 0.0 and not motion.backing)
    seen_ey = float(target[1] - snap.ee[1])  # what it sees now, not where it expects the tool to be
    if recovery.finger_against(inside, motion.backing, seen_ey, room):
        return recovery.back_out(op, ee, face_x, tips_x, STANDOFF_M, snap)
    motion.backing = False
    if inside:
        if abs(ex) < min(tol_xy, GRASP_DEPTH_TOL_M) and abs(ey) < room and abs(ez) < tol_z:
            lapse = op.stick.lapse_push()
            if lapse is not None:
                return lapse  # its eyes elsewhere, its hand keeps pushing the gripper on into the object
            change_stage(op, Stage.CLOSING)
            op.hold.grasp_ee_z = float(snap.ee[2])
            op.hold.grasp_object_z = float(pos[2])
            return op.stick.press(lt=True, keep_stick=op.trust.wary())
        if abs(ez) >= tol_z and (op.stick.mode is ControlMode.Z or abs(ex) < min(tol_xy, GRASP_DEPTH_TOL_M)):
            return op.move(np.array([0.0, 0.0, ez]), ControlMode.Z, abs(ez), target, snap)
        return _forward(op, ex, ey, tol_y, target, snap)
    return _line_up(op, goal, snap, pos, target, ee, (ex, ey, ez), (tol_xy, tol_y, tol_z), (room, face_x, tips_x))


def _line_up(op: SimulatedOperator, goal: SubGoal, snap: Snapshot, pos: np.ndarray, target: np.ndarray,
             ee: np.ndarray, error: tuple[float, float, float], tols: tuple[float, float, float],
             where: tuple[float, float, float]) -> JoystickState:
    """In front of the object: lined up (y and height) it goes forward, else it lines up. error: (ex, ey, ez) m,
    target minus tool; tols: (x-y, y, z) tolerances, m; where: (room between the pads, the face's x, the
    fingertips' x), m."""
    motion, mode = op.motion, op.stick.mode
    ex, ey, ez = error
    tol_xy, tol_y, tol_z = tols
    room, face_x, tips_x = where
    # Lined up (y and height) it goes forward, squaring up sideways as it goes; the farther its fingertips are
    # from the face, the more sideways error it lets stand (a funnel: every sideways push is one the robot can
    # pull on, and it has the rest of the way to correct it).
    tol_lane = tol_y + LANE_FUNNEL * max(0.0, face_x - ENTRY_M - tips_x)
    if motion.lined_up and (abs(ey) > max(tol_lane, room) or abs(ez) > 2.0 * tol_z):
        motion.lined_up = False
        motion.lost_line_ups += 1
        motion.drift_sides += recovery.drift_side(ey)
    if not motion.lined_up and abs(ey) < tol_lane and abs(ez) < tol_z:
        motion.lined_up = True
    if motion.lined_up:
        return _forward(op, ex, ey, tol_lane, target, snap)
    line_x = _line_up_x(op, snap, goal, pos)
    # A correction it starts beyond its tolerance it carries on to half of it (it aims at the middle); both
    # off, it finishes what the current mode does (a switch costs), unless the other drifted far.
    y_off = abs(ey) >= (0.5 * tol_y if mode is ControlMode.XY else tol_y)
    z_off = abs(ez) >= (0.5 * tol_z if mode is ControlMode.Z else tol_z)
    if y_off and (not z_off or mode is ControlMode.XY or abs(ey) > DRIFT_LIMIT * tol_y):
        back_to_line = abs(ey) > LANE_SLACK_M and line_x < face_x - STANDOFF_M - op.gripper.fingertip_reach_m - 1e-9
        if float(ee[0]) <= line_x + tol_xy or back_to_line:
            # Before the line-up point, or far off its lane and level with what stands beside it: to the
            # line-up point.
            aim = np.array([line_x, target[1], ee[2]])
            d = aim - ee
            return op.move(np.array([d[0], d[1], 0.0]), ControlMode.XY, norm(d[:2]), target, snap)
        # Past the line-up point, fingertips still in front of the face: sideways in place (or, steering
        # through, sideways as it goes on).
        return op.move(np.array([_steer_forward(op, ex, ey), ey, 0.0]), ControlMode.XY, abs(ey), target, snap)
    return op.move(np.array([0.0, 0.0, ez]), ControlMode.Z, abs(ez), target, snap)


def _forward(op: SimulatedOperator, ex: float, ey: float, tol_y: float, target: np.ndarray,
             snap: Snapshot) -> JoystickState:
    """In the x-y mode, one axis at a time as a person nudges a stick: straight on along x, or, once off to
    one side by its tolerance, sideways until it is within half of it (ex, ey: m, target minus tool). With
    ``steer_forward_ratio`` > 0 the sideways correction keeps that multiple of its deflection forward (it
    steers through the lane rather than stopping to square up; docs/simulated-participants.md section 3.2).
    Straight on, having lost its line-up that often, it leans against the side it was drawn to
    (``recovery.pull_lean``)."""
    motion = op.motion
    if abs(ey) >= (0.5 if motion.squaring else 1.0) * tol_y:
        motion.squaring = True
        # Stopped beside the decoys, every sideways nudge is one the assistance amplifies toward the decoy on
        # that side; kept moving forward, the decoys fall behind and the pull fades (section 3.1).
        return op.move(np.array([_steer_forward(op, ex, ey), ey, 0.0]), ControlMode.XY, abs(ey), target, snap)
    motion.squaring = False
    lean = recovery.pull_lean(op) if ex > 0.0 else 0.0
    if lean != 0.0:
        return op.move(np.array([ex, lean * ex, 0.0]), ControlMode.XY, abs(ex), target, snap)
    return op.move(np.array([ex, 0.0, 0.0]), ControlMode.XY, abs(ex), target, snap)


def _steer_forward(op: SimulatedOperator, ex: float, ey: float) -> float:
    """The forward deflection (same units as ``ey``, m) it keeps in a sideways correction of ``ey`` while its
    object is still ahead (``ex`` > 0, m): ``steer_forward_ratio`` x |ey| (0: a sideways nudge alone)."""
    return op.params.steer_forward_ratio * abs(ey) if ex > 0.0 else 0.0


def _line_up_x(op: SimulatedOperator, snap: Snapshot, goal: SubGoal, pos: np.ndarray) -> float:
    """m, base x: where it lines its fingertips up, STANDOFF_M in front of the nearest front face of the object
    and of anything standing beside the lane the open gripper sweeps to it (within LANE_MARGIN_M of it)."""
    lane = op.gripper.outer_half_width_m + LANE_MARGIN_M
    x, y = float(pos[0]), float(pos[1])
    front = x - goal.half_width_m
    for name, other in snap.objects.items():
        if name == goal.object_name or not all_finite(other):
            continue
        ox, oy, _ = other.tolist()  # floats: the same differences as numpy's, without a numpy scalar each
        if abs(oy - y) < lane + recovery.NEIGHBOUR_HALF_WIDTH_M and ox < x:
            front = min(front, ox - recovery.NEIGHBOUR_HALF_WIDTH_M)
    return front - STANDOFF_M - op.gripper.fingertip_reach_m


def closing(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """Wait for the gripper to close, then lift (remembering how it holds the object)."""
    waiting = recovery.wait_for_gripper(op, snap, closed=True)
    if waiting is not None:
        return waiting
    change_stage(op, Stage.LIFT)
    op.hold.grasp_ee_z = float(snap.ee[2])
    pos = snap.objects.get(goal.object_name)
    if pos is not None:
        op.hold.grasp_object_z = float(pos[2])
        op.hold.hold_offset = snap.ee - pos
    return op.stick.neutral()


def opening_retry(op: SimulatedOperator, goal: SubGoal, snap: Snapshot) -> JoystickState:
    """Wait for the gripper to open, then grasp again."""
    waiting = recovery.wait_for_gripper(op, snap, closed=False)
    if waiting is not None:
        return waiting
    change_stage(op, Stage.GRASP)
    return op.stick.neutral()
