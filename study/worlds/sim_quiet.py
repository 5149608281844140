"""Quiet ticks of the PyBullet world (``SimSettings.kinematic_free_space``): no physics where nothing can touch.

A control tick is quiet when nothing can come into contact during it. Then the arm moves kinematically (its
joints advance by exactly the commanded joint velocities over the tick; a held object is carried rigidly
where the grasp constraint holds it) and the physics is not stepped: the free objects, all at rest, stay
where they are, as they would. Otherwise the world steps its physics as always.

``KinematicTicks.try_tick`` decides after the fact: it moves the arm, measures how far any point of it (and
of the held object) moved in the tick, and checks that at the new posture the arm and the held object are
clear of every other body by ``contact_margin_m`` plus that distance, so that no point came within the margin
of anything during the tick. If not, it puts everything back exactly as it was and the world runs the
physics step instead. A point's motion is bounded by its link frame's displacement plus the link's rotation
angle times the link's extent (the farthest corner of its bounding box from its frame); the tick's arc is
short enough that its chord is its length (0.1 s at the study's speeds: a few millimetres).

The free objects must each have ended ``rest_ticks`` consecutive dynamic ticks at rest (``count_rest``);
one that something moved (the roommate) counts from 0 again (``disturbed``).

Two things make a run of quiet ticks cheap without changing any decision or any number:

* The link frames before a tick are those after the last quiet tick when the joints stand where that tick
  left them (forward kinematics is a function of the joint positions alone): they are not computed again.
* The clearance is bounded instead of queried every tick. A tick that queries measures the true clearance
  out to ``CLEARANCE_LOOKAHEAD_M`` beyond the margin (one ``getClosestPoints`` per body, as the exact check
  makes, at a larger distance). While the arm's points have moved in all, since that posture, less than that
  clearance allows (``Clearance.holds``), no point can be within the margin plus the tick's motion of
  anything, so the exact check would pass and is not made. The bound holds only while nothing else moved:
  the joints and the free objects' poses are those the measured tick left, the same object is held, and no
  dynamic tick came between (``count_rest`` and ``disturbed`` drop it). A clearance measured within
  ``CLEARANCE_TOLERANCE_M`` of the margin is not trusted: today's exact check decides that tick.

Frames: the robot's base frame (x forward, y left, z up); metres, seconds, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from study.worlds import gen3
from study.worlds.sim_arm import ArmController
from study.worlds.sim_render import p
from study.worlds.sim_settings import SimSettings
from vosa.arrays import norm

# The farthest (m) a held object of the study's scenes reaches beyond the hand (a 0.2 m bottle held low).
HELD_REACH_M = 0.3
# How far (m) beyond the tick's margin a measuring query looks: a query costs about the same out to 0.2 m, and
# 10 cm of clearance lets the arm travel 5 cm (10 ticks at the study's 5 cm/s) before it is measured again.
CLEARANCE_LOOKAHEAD_M = 0.1
# The slack (m) kept between a measured clearance and the exact check's threshold: Bullet's GJK distances agree
# to about 1e-7 m from query to query; this is a thousand times that.
CLEARANCE_TOLERANCE_M = 1e-4


@dataclass(frozen=True)
class Held:
    """The object in the gripper: its body id, the link its grasp constraint holds it to and its pose in that
    link's COM frame (position (3,), quaternion xyzw (4,)), its reach (m: the farthest its surface lies from
    that link's frame) and the robot links it does not collide with (the fingers and the hand)."""

    uid: int
    link: int
    position: tuple[float, ...]
    orientation: tuple[float, ...]
    reach_m: float
    gripper_links: frozenset[int]


@dataclass
class Clearance:
    """The clearances measured in a run of quiet ticks, per body and part of the arm, and the motion since.

    The parts: the base (which never moves), each link of ``KinematicTicks.links``, and the held object. The
    rows: the static bodies and the free objects (``KinematicTicks.bodies``), which do not move in quiet
    ticks, and last the held object, which moves with the arm. clear_m (rows, parts): each part's least
    distance (m) to that row's body (the base's to the table does not count, as in the exact check; in the last
    row each link's but the gripper's, infinite when nothing is held), ``CLEARANCE_LOOKAHEAD_M`` beyond the
    margin where nothing is nearer. travel_m (rows, parts): the sums of each part's motion bounds since its row
    was measured (in the last row the part's and the held object's summed: both move). key: the joint
    positions, the free objects and their poses and the grasp that the last tick of the run left.
    """

    clear_m: np.ndarray
    travel_m: np.ndarray
    key: tuple[object, ...]

    def advance(self, motion: np.ndarray, moved: float, margin: float) -> np.ndarray:
        """Add a tick that moved each part's points at most ``motion`` (parts,) m, none more than ``moved``; the
        rows (a mask) whose bound no longer keeps the exact check's clearance ``margin + moved``."""
        self.travel_m += motion
        self.travel_m[-1] += motion[-1]
        short: np.ndarray = np.min(self.clear_m - self.travel_m, axis=1) < margin + moved + CLEARANCE_TOLERANCE_M
        return short


def _angles(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """The rotation angles (rad) between the rows of two (N, 4) arrays of unit quaternions (x, y, z, w)."""
    dot = np.abs(np.einsum("ij,ij->i", q0, q1))
    angles: np.ndarray = 2.0 * np.arccos(np.minimum(1.0, dot))
    return angles


def _frames(states: list[tuple[tuple[float, ...], ...]], position: int) -> tuple[np.ndarray, np.ndarray]:
    """The (N, 3) positions and (N, 4) orientations at ``position`` and ``position + 1`` of getLinkStates rows."""
    return np.array([s[position] for s in states]), np.array([s[position + 1] for s in states])


class KinematicTicks:
    """Quiet ticks for one attempt's arm (``client``, ``robot``, its ``ArmController``) among the static
    bodies ``static_uids`` (table, fixtures, room), with the control period ``dt`` (s)."""

    def __init__(
        self,
        client: int,
        robot: int,
        arm: ArmController,
        static_uids: list[int],
        settings: SimSettings,
        dt: float,
    ) -> None:
        self.client, self.robot, self.arm, self.dt = client, robot, arm, dt
        self.settings = settings
        # Every link but the base, which is fixed to the world (and stands on the table).
        self.links = list(range(p.getNumJoints(robot, physicsClientId=client)))
        states = p.getLinkStates(robot, self.links, computeForwardKinematics=True, physicsClientId=client)
        self.extent = np.zeros(len(self.links))
        for i, (link, state) in enumerate(zip(self.links, states, strict=True)):
            lo, hi = (np.array(v) for v in p.getAABB(robot, link, physicsClientId=client))
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            self.extent[i] = float(np.max(np.linalg.norm(corners - np.array(state[4]), axis=1)))
        # Static bodies the arm (with the largest object held) cannot reach are never checked: the room's walls
        # and floor beyond the arm's chain length from its base.
        base = np.array(p.getBasePositionAndOrientation(robot, physicsClientId=client)[0])
        # The chain from the base through the arm's joints to the TCP: offsets fixed in every posture.
        chain = np.array([base, *(states[self.links.index(j)][4] for j in (*arm.arm_joints, arm.tcp_link))])
        reach = float(np.sum(np.linalg.norm(np.diff(chain, axis=0), axis=1)) + np.max(self.extent)) + HELD_REACH_M
        self.static_uids = [uid for uid in static_uids if self._distance(uid, base) <= reach]
        self.rest: dict[int, int] = {}  # body id -> consecutive dynamic ticks it ended at rest
        # The joints whose positions fix every link frame (the arm's and the fingers'), and the arm's among them.
        self.movable = list(arm.movable)
        self.arm_cols = [self.movable.index(j) for j in arm.arm_joints]
        # After the last quiet tick: its joint positions, its getLinkStates rows and their frames (positions,
        # orientations), which are the next tick's "before" while the joints stand there.
        self._last: tuple[tuple[float, ...], list[tuple[tuple[float, ...], ...]], np.ndarray, np.ndarray] | None = None
        self.clearance: Clearance | None = None  # the bound of the current run of quiet ticks, if any

    def _distance(self, uid: int, point: np.ndarray) -> float:
        """m: from ``point`` to the nearest corner-clamped point of body ``uid``'s bounding box."""
        lo, hi = (np.array(v) for v in p.getAABB(uid, physicsClientId=self.client))
        return float(np.linalg.norm(point - np.clip(point, lo, hi)))

    def disturbed(self, uid: int) -> None:
        """Something other than the physics moved body ``uid``: it must come to rest again."""
        self.rest[uid] = 0
        self.clearance = None

    def count_rest(self, free: list[int]) -> None:
        """After a dynamic tick: count, for each free object's body id in ``free``, the consecutive dynamic
        ticks it has ended at rest; an object not free (held) starts from 0 when it is free again."""
        self.clearance = None  # the physics may have moved anything
        s = self.settings
        counts = {}
        for uid in free:
            lin, ang = p.getBaseVelocity(uid, physicsClientId=self.client)
            at_rest = math.hypot(*lin) < s.rest_speed_m_s and math.hypot(*ang) < s.rest_rate_rad_s
            counts[uid] = self.rest.get(uid, 0) + 1 if at_rest else 0
        self.rest = counts

    def try_tick(self, free: list[int], held: Held | None = None) -> bool:
        """Run this tick kinematically if it is quiet; whether it was (if not, nothing has changed).

        free: the body ids of the objects not held. held: the object in the gripper, if any.
        """
        if any(self.rest.get(uid, 0) < self.settings.rest_ticks for uid in free):
            return False
        c, robot = self.client, self.robot
        arm = self.arm.arm_joints
        joints = p.getJointStates(robot, self.movable, physicsClientId=c)
        positions = tuple(s[0] for s in joints)
        q0, qdot0 = [positions[i] for i in self.arm_cols], [joints[i][1] for i in self.arm_cols]
        last = self._last
        if last is not None and last[0] == positions:
            before, p0, r0 = last[1], last[2], last[3]
        else:
            before = p.getLinkStates(robot, self.links, computeForwardKinematics=True, physicsClientId=c)
            p0, r0 = _frames(before, 4)
        qdot = self.arm.commanded.copy()
        q = np.asarray(q0) + qdot * self.dt
        within = np.clip(q, gen3.GEN3_LOWER, gen3.GEN3_UPPER)
        qdot[within != q] = 0.0  # stopped at a hard limit, as the joint's limit constraint would stop it
        targets = within.tolist()
        p.resetJointStatesMultiDof(robot, arm, targetValues=[[a] for a in targets],
                                   targetVelocities=[[w] for w in qdot.tolist()], physicsClientId=c)
        after = p.getLinkStates(robot, self.links, computeLinkVelocity=held is not None,
                                computeForwardKinematics=True, physicsClientId=c)
        p1, r1 = _frames(after, 4)
        turned = _angles(r0, r1)
        # np.linalg.norm(p1 - p0, axis=1) as it computes it, without its dispatch.
        shift = p1 - p0
        link_motion = np.sqrt(np.add.reduce(shift * shift, axis=1)) + turned * self.extent
        moved = float(link_motion.max())
        held_motion = 0.0
        held_before = None
        if held is not None:
            i = self.links.index(held.link)
            a, b = before[i], after[i]
            # The held object turns with its link; its reach is from the link's COM frame (the constraint's).
            held_motion = norm(np.subtract(b[0], a[0])) + float(turned[i]) * held.reach_m
            moved = max(moved, held_motion)
            held_before = (p.getBasePositionAndOrientation(held.uid, physicsClientId=c),
                           p.getBaseVelocity(held.uid, physicsClientId=c))
            pos, orn = p.multiplyTransforms(b[0], b[1], held.position, held.orientation)
            p.resetBasePositionAndOrientation(held.uid, pos, orn, physicsClientId=c)
            # With the hand's velocity at the object's centre: a dynamic tick after this one starts with the
            # constraint satisfied and the object at rest relative to the hand.
            # In floats, as np.cross computes it (each product rounded, then the difference): the same bits.
            (w0, w1, w2), (ox, oy, oz) = b[7], (pos[0] - b[0][0], pos[1] - b[0][1], pos[2] - b[0][2])
            cross = (w1 * oz - w2 * oy, w2 * ox - w0 * oz, w0 * oy - w1 * ox)
            linear = [v + w for v, w in zip(b[6], cross, strict=True)]
            p.resetBaseVelocity(held.uid, linear, list(b[7]), physicsClientId=c)
        settled = list(positions)
        for k, i in enumerate(self.arm_cols):
            settled[i] = targets[k]
        now = tuple(settled)
        # What the clearance bound must find unchanged at the next tick: the joints, the free objects, the grasp.
        key = (now, tuple(free), tuple(p.getBasePositionAndOrientation(uid, physicsClientId=c) for uid in free),
               held)
        motion = np.concatenate(((0.0,), link_motion, (held_motion,)))  # the parts of ``Clearance``
        if self._quiet_clearance(motion, moved, free, held, (positions, *key[1:]), key):
            self._last = (now, after, p1, r1)
            return True
        p.resetJointStatesMultiDof(robot, arm, targetValues=[[a] for a in q0], targetVelocities=[[w] for w in qdot0],
                                   physicsClientId=c)
        if held is not None and held_before is not None:
            (pos, orn), (lin, ang) = held_before
            p.resetBasePositionAndOrientation(held.uid, pos, orn, physicsClientId=c)
            p.resetBaseVelocity(held.uid, lin, ang, physicsClientId=c)
        return False

    def settled(self) -> tuple[tuple[float, ...], tuple[float, ...], list[float]]:
        """Where the last quiet tick left the arm (read back from the physics, it is the same): the TCP's
        position (3,) m and orientation (4,) xyzw and the arm's joint positions (7,) rad, base frame."""
        assert self._last is not None, "no quiet tick yet"
        positions, after = self._last[0], self._last[1]
        tcp = after[self.links.index(self.arm.tcp_link)]
        return tcp[4], tcp[5], [positions[i] for i in self.arm_cols]

    def _quiet_clearance(self, motion: np.ndarray, moved: float, free: list[int], held: Held | None,
                         start: tuple[object, ...], end: tuple[object, ...]) -> bool:
        """Whether the arm, whose parts moved at most ``motion`` (``Clearance``'s parts) m this tick, none more
        than ``moved``, is clear: farther than the margin plus ``moved`` from every other body (``_clear``).
        Decided by the run's bound where it holds (``Clearance``), by measuring again the bodies where it does
        not, and by the exact check where a measured clearance is within ``CLEARANCE_TOLERANCE_M`` of the
        threshold. ``start``, ``end``: the joint positions, free objects, their poses and the grasp at the
        tick's start and end (the bound's key)."""
        margin = self.settings.contact_margin_m
        threshold = margin + moved
        reach, need = threshold + CLEARANCE_LOOKAHEAD_M, threshold + CLEARANCE_TOLERANCE_M
        bodies = [*self.static_uids, *free]
        bound = self.clearance
        if bound is None or bound.key != start:
            shape = (len(bodies) + 1, len(self.links) + 2)
            bound = Clearance(np.full(shape, reach), np.zeros(shape), end)
            rows = np.ones(len(bodies) + 1, dtype=bool)
            if held is None:
                bound.clear_m[-1] = np.inf
                rows[-1] = False
        else:
            rows = bound.advance(motion, moved, margin)
        self.clearance = None
        for r in np.flatnonzero(rows):
            if r < len(bodies):
                bound.clear_m[r] = self._measure(bodies[r], bool(r < len(self.static_uids)), reach, held)
            elif held is not None:
                bound.clear_m[r] = self._measure_held(held, reach)
            bound.travel_m[r] = 0.0
            if np.min(bound.clear_m[r]) < need:
                return self._clear(threshold, free, held)
        bound.key = end
        self.clearance = bound
        return True

    def _measure(self, uid: int, static: bool, reach: float, held: Held | None) -> np.ndarray:
        """The clearances (m, per part of ``Clearance``) from the arm and the held object to body ``uid`` (a
        static body, or a free object), out to ``reach`` (``reach`` where nothing is nearer), as ``_clear``
        checks them."""
        c = self.client
        out = np.full(len(self.links) + 2, reach)
        for pt in p.getClosestPoints(self.robot, uid, reach, physicsClientId=c):
            # pt[3]: the robot's link, -1 its base (part 0), which stands on the table (as in _clear).
            if (pt[3] != -1 or not static) and pt[8] < out[pt[3] + 1]:
                out[pt[3] + 1] = pt[8]
        if held is not None:
            for pt in p.getClosestPoints(held.uid, uid, reach, physicsClientId=c):
                out[-1] = min(out[-1], pt[8])
        return out

    def _measure_held(self, held: Held, reach: float) -> np.ndarray:
        """The clearances (m, per part) from the arm's links other than the gripper's to the held object."""
        out = np.full(len(self.links) + 2, reach)
        for pt in p.getClosestPoints(self.robot, held.uid, reach, physicsClientId=self.client):
            if pt[3] not in held.gripper_links and pt[8] < out[pt[3] + 1]:
                out[pt[3] + 1] = pt[8]
        return out

    def _clear(self, margin: float, free: list[int], held: Held | None) -> bool:
        """Whether the arm and the held object are farther than ``margin`` (m) from every other body."""
        c, robot = self.client, self.robot
        for uid in self.static_uids:
            # The base (link -1) stands on the table and never moves: its contact there is no news.
            if any(pt[3] != -1 for pt in p.getClosestPoints(robot, uid, margin, physicsClientId=c)):
                return False
        for uid in free:
            if p.getClosestPoints(robot, uid, margin, physicsClientId=c):
                return False
        if held is None:
            return True
        for uid in (*self.static_uids, *free):
            if p.getClosestPoints(held.uid, uid, margin, physicsClientId=c):
                return False
        # The fingers and the hand do not collide with what they hold; the rest of the arm does.
        near = p.getClosestPoints(robot, held.uid, margin, physicsClientId=c)
        return all(pt[3] in held.gripper_links for pt in near)
