"""How a simulated participant recovers when something goes wrong: every such rule, with its named constants.

What it notices, and what it does then (docs/simulated-participants.md section 3):

* its target object moved (the roommate) by more than ``REPLAN_DISTANCE_M``: it re-plans the approach
  (``replan_if_moved``);
* the open gripper's outer faces come within ``KEEP_OFF_M`` of something standing beside them: a sideways move
  away from it, before anything else, taking the stick back if it had let the robot drive (``keep_off``,
  ``move_off``);
* a finger is against the object, not beside it (what it sees puts the object more than the room between the
  pads + ``FINGER_ON_FACE_M`` off the pads' centre): it backs out along -x until its fingertips are
  ``BACK_OUT_FRACTION`` of its line-up standoff in front of the face, and lines up again (``finger_against``,
  ``back_out``);
* the gripper is closed when it comes to grasp (closed on nothing): it opens first (``open_to_grasp_again``);
* lifting, once the tool rose ``LIFT_CHECK_M``, the object rose less than ``CAME_ALONG_FRACTION`` of that: the
  grasp failed, it opens and grasps again (``grasp_failed``, ``open_to_grasp_again``);
* carrying, the object is more than ``SLIP_M`` from where its hand holds it: it slipped, it opens and grasps
  again (``slipped``, ``open_to_grasp_again``);
* the gripper opened while it carried (the robot's doing), or the object is gone: it starts the grasp over
  (``grasp_again``);
* a press of the gripper did not take within ``GRIPPER_RETRY_S`` + its reaction time: it presses again
  (``wait_for_gripper``, the one wait of the stages that begin with a press of the gripper);
* going in to grasp, it has lost its line-up in front of the object ``LINE_UP_TRIES`` times in this sub-goal
  (each push in drifted off its lane and the correction back did not hold): it stops steering its pushes around
  the objects it saw the robot drawn to that lie beyond its object, within ``BEYOND_COS`` of its direction
  (``attractors_passed_over``);
* and with ``pull_lean`` on, from then on it pushes forward leaning against the side its lane was lost to on
  average, before the pull comes (``pull_lean``, ``drift_side``);
* the robot's own return to the sensing pose does not start within ``RETURN_WAIT_S`` + its reaction time after
  the release: it presses Y (``return_overdue``);
* back at the sensing pose, the object is not within ``PLACED_FRACTION`` of its placement's radius and at its
  height (within ``PLACED_Z_M``): it does the sub-goal again (``placed``, ``grasp_again``).

Units: metres in the robot's base frame; seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from study.simulated.plan import SubGoal
from study.simulated.stages import Stage, change_stage
from study.simulated.stick import unit
from study.simulated.view import Snapshot
from study.worlds.gripper import GripperGeometry
from vosa.arrays import all_finite, norm
from vosa.joystick import ControlMode, JoystickState

if TYPE_CHECKING:
    from study.simulated.operator import SimulatedOperator

REPLAN_DISTANCE_M = 0.03  # its target moved this much: re-plan the approach
KEEP_OFF_M = 0.008  # m: the gripper's outer face this close to something beside it: it moves away from it
NEIGHBOUR_HALF_WIDTH_M = 0.04  # m: the half width it allows for another object (it sees it, not its size)
FINGER_ON_FACE_M = 0.006  # m a pad overlaps an object's face before it sees a finger pushing on it, not past it
BACK_OUT_FRACTION = 0.5  # of its line-up standoff: it backs out until its fingertips are this far before the face
LIFT_CHECK_M = 0.03  # m the tool has risen when it checks that the object came along
CAME_ALONG_FRACTION = 0.5  # of the tool's rise: the object rose less, the grasp failed
SLIP_M = 0.05  # m: the held object this far from where its hand holds it has slipped out
GRIPPER_RETRY_S = 1.5  # s (plus its reaction time) after a press of the gripper that did not take: press again
RETURN_WAIT_S = 1.0  # s after the release it waits for the robot's own return before pressing Y
PLACED_FRACTION = 0.8  # of a placement's radius: a released object this close is placed; farther, it redoes it
PLACED_Z_M = 0.025  # m: and at the placement's height within this (lower: it fell off)
LINE_UP_TRIES = 10  # line-ups lost in front of its object in one sub-goal before it re-judges the attractors
BEYOND_COS = math.cos(math.radians(45.0))  # an attractor behind its object and this close to its direction


def replan_if_moved(op: SimulatedOperator, pos: np.ndarray) -> None:
    """Remember where its target object ``pos`` stands; when it moved by more than REPLAN_DISTANCE_M since it
    planned, re-plan: hands back on the stick, the approach from the x-y stage with a fresh judgement."""
    motion = op.motion
    if motion.planned_object is None:
        motion.planned_object = pos.copy()
        return
    if norm(pos - motion.planned_object) > REPLAN_DISTANCE_M:
        op.counts["replans"] += 1
        motion.planned_object = pos.copy()
        op.trust.released = False
        op.trust.probe_open = False
        motion.xy_stage = True
        op.new_approach()


def keep_off(objects: Mapping[str, np.ndarray], ee: np.ndarray, exclude: str, gripper: GripperGeometry,
             table_height_m: float) -> float | None:
    """The sign (+1: toward +y) of the sideways move that takes the open gripper's outer faces away from an
    object (other than ``exclude``) they are within KEEP_OFF_M of, beside it along x; None when clear.
    It sees the objects' positions and allows NEIGHBOUR_HALF_WIDTH_M for their size; of the ``gripper``, the
    outer faces of its open fingers and the fingertips (the tool point at ``ee``, m)."""
    outer = gripper.outer_half_width_m
    x, y, z = ee.tolist()  # floats: the same differences as numpy's, without a numpy scalar each
    tips_x = x + gripper.fingertip_reach_m
    worst, sign = KEEP_OFF_M, None
    for name, other in objects.items():
        if name == exclude or not all_finite(other):
            continue
        ox, oy, oz = other.tolist()
        beside = tips_x > ox - NEIGHBOUR_HALF_WIDTH_M and x < ox + NEIGHBOUR_HALF_WIDTH_M
        below_top = z < 2.0 * oz - table_height_m
        dy = y - oy
        gap = abs(dy) - outer - NEIGHBOUR_HALF_WIDTH_M
        if beside and below_top and abs(dy) > outer and gap < worst:
            worst, sign = gap, (1.0 if dy >= 0.0 else -1.0)
    return sign


def move_off(op: SimulatedOperator, away: float, ee: np.ndarray, snap: Snapshot, ahead: bool = False) -> JoystickState:
    """The gripper is about to brush against something beside it: away from it first (``away``: the side,
    +1 toward +y), whatever else, even toward an object the robot pulls to; it takes the stick back. ahead:
    it is going in to its object, still ahead (+x), not backing out from it: with ``steer_forward_ratio`` > 0 it
    keeps that much forward deflection per unit sideways (it slides past what it keeps off;
    docs/simulated-participants.md section 3.2)."""
    if op.trust.released:
        op.trust.take_over()
    op.motion.lined_up = False
    op.trust.evading = True
    forward = op.params.steer_forward_ratio if ahead else 0.0
    aside = unit(np.array([forward, away, 0.0]))
    return op.move(aside, ControlMode.XY, KEEP_OFF_M, ee + KEEP_OFF_M * aside, snap)


def finger_against(inside: bool, backing: bool, seen_ey: float, room_m: float) -> bool:
    """Whether a finger is against the object, not beside it: the fingertips past its face (``inside``) and
    what it sees (``seen_ey``, m, the object's y off the pads' centre) beyond the room between the pads
    (``room_m``) by FINGER_ON_FACE_M, or it is already backing out."""
    return inside and (backing or abs(seen_ey) > room_m + FINGER_ON_FACE_M)


def back_out(op: SimulatedOperator, ee: np.ndarray, face_x: float, tips_x: float, standoff_m: float,
             snap: Snapshot) -> JoystickState:
    """Back out along -x (the face at ``face_x``, its fingertips at ``tips_x``, m) until the fingertips are
    BACK_OUT_FRACTION x ``standoff_m`` in front of the face, aiming for the line-up standoff; the robot pushing
    a finger into the object while it let it drive: it takes the stick back."""
    op.motion.backing = tips_x > face_x - standoff_m * BACK_OUT_FRACTION
    if op.trust.released:
        op.trust.take_over()  # the robot is pushing a finger into it: stop it
    op.motion.lined_up = False
    out = np.array([face_x - standoff_m - op.gripper.fingertip_reach_m, ee[1], ee[2]])
    return op.move(np.array([-1.0, 0.0, 0.0]), ControlMode.XY, float(ee[0]) - out[0], out, snap)


def attractors_passed_over(op: SimulatedOperator, snap: Snapshot, pos: np.ndarray,
                           half_width_m: float) -> frozenset[str]:
    """The attractors (objects it saw the robot drawn to, study.simulated.trust) it no longer steers its stick
    around while it grasps its object at ``pos`` (m, base frame; ``half_width_m``, m, its half width): none until
    it has lost its line-up in front of the object LINE_UP_TRIES times in this sub-goal; then those that lie
    beyond its object as it sees them from the tool (behind its far side along +x, the way it goes in, and
    horizontally within BEYOND_COS of the object's direction). Steering
    around such an attractor turns every correction toward the object's lane into a move back along -x, and each
    push in drifts off the lane again; a person who sees the same correction fail that often sees that pushing
    for its own object points at what lies behind it, and pushes for its object (docs/simulated-participants.md
    section 3)."""
    if op.motion.lost_line_ups < LINE_UP_TRIES or not op.trust.attractors:
        return frozenset()
    own = (pos - snap.ee)[:2]
    own_distance = norm(own)
    beyond = set()
    for name in op.trust.attractors:
        other = snap.objects.get(name)
        if other is None or not all_finite(other):
            continue
        offset = (other - snap.ee)[:2]
        behind = float(other[0]) > float(pos[0]) + half_width_m  # past the object's far side, along the approach
        if own_distance > 1e-9 and behind and float(offset.dot(own)) > BEYOND_COS * norm(offset) * own_distance:
            beyond.add(name)
    return frozenset(beyond)


def drift_side(ey: float) -> float:
    """The side the tool had drifted to when it lost its line-up, from ``ey`` (m, its object's y minus the
    tool's): +1 the tool +y of its lane, -1 -y of it, 0 level (a loss in height)."""
    return -1.0 if ey > 0.0 else 1.0 if ey < 0.0 else 0.0


def pull_lean(op: SimulatedOperator) -> float:
    """The sideways deflection (+ toward +y) per unit of forward deflection it pushes in with: 0 until it has
    lost its line-up LINE_UP_TRIES times in this sub-goal; then ``pull_lean`` against the mean side its lane
    was lost to (all to one side: the whole ``pull_lean``; as often to either side: none). People who meet a
    steady push off their path learn to aim against it before it comes (adaptation to a force field, Shadmehr
    and Mussa-Ivaldi 1994; docs/simulated-participants.md section 3.2)."""
    motion = op.motion
    if op.params.pull_lean == 0.0 or motion.lost_line_ups < LINE_UP_TRIES:
        return 0.0
    return -op.params.pull_lean * motion.drift_sides / motion.lost_line_ups


def grasp_failed(rise_m: float, came_along_m: float) -> bool:
    """Lifting: the tool rose ``rise_m`` and the object ``came_along_m``; the grasp failed when, LIFT_CHECK_M
    up, the object rose less than CAME_ALONG_FRACTION of the tool's rise."""
    return rise_m > LIFT_CHECK_M and came_along_m < CAME_ALONG_FRACTION * rise_m


def slipped(ee: np.ndarray, pos: np.ndarray, hold_offset: np.ndarray) -> bool:
    """The held object at ``pos`` is more than SLIP_M from where the hand at ``ee`` holds it (``hold_offset``:
    the tool's offset from the object when it lifted it)."""
    return norm(ee - pos - hold_offset) > SLIP_M


def open_to_grasp_again(op: SimulatedOperator, *, failed: bool) -> JoystickState:
    """Open the gripper (RT) and, once it is open, grasp again (OPENING_RETRY). failed: the grasp failed or
    the object slipped (a regrasp); False: the gripper was closed on nothing when it came to grasp."""
    if failed:
        op.counts["regrasps"] += 1
    change_stage(op, Stage.OPENING_RETRY)
    return op.stick.press(rt=True)


def grasp_again(op: SimulatedOperator, *, failed: bool) -> JoystickState:
    """Start the sub-goal's grasp over (GRASP), hands off this tick. failed: the object was not placed (a
    regrasp); False: the gripper opened while it held the object (the robot's doing), or the object is gone."""
    if failed:
        op.counts["regrasps"] += 1
    change_stage(op, Stage.GRASP)
    return op.stick.neutral()


def wait_for_gripper(op: SimulatedOperator, snap: Snapshot, *, closed: bool) -> JoystickState | None:
    """The one wait for the gripper, in a stage that began with a press of it: None once the delayed view
    ``snap`` shows it ``closed`` (or open) since the press; until then hands off, and when the press did not
    take within GRIPPER_RETRY_S + its reaction time, it presses again (LT to close, RT to open; the wait runs
    from the new press). Closing while wary, the thumb stays on the stick."""
    progress, now = op.progress, op.clock.now
    if snap.gripper_closed == closed and snap.time >= progress.since - 1e-9:
        return None
    if now - progress.since > GRIPPER_RETRY_S + op.params.reaction_time_s:
        progress.since = now
        return op.stick.press(lt=closed, rt=not closed, keep_stick=closed and op.trust.wary())
    return op.stick.neutral()


def return_overdue(waited_s: float, reaction_time_s: float) -> bool:
    """The robot's return has not started ``waited_s`` after the release (or the last Y): time to press Y."""
    return waited_s > RETURN_WAIT_S + reaction_time_s


def placed(goal: SubGoal, pos: np.ndarray) -> bool:
    """Whether the released object rests where it wanted it: within PLACED_FRACTION of the placement's
    radius horizontally (a margin: it judges by eye) and at its height (within PLACED_Z_M; a fallen
    object is lower)."""
    place = np.asarray(goal.place_at, dtype=float)
    near = norm(pos[:2] - place[:2]) <= PLACED_FRACTION * goal.place_radius_m
    return bool(near and abs(pos[2] - place[2]) <= PLACED_Z_M)
