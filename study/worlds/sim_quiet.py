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

# The farthest (m) a held object of the study's scenes reaches beyond the hand (a 0.2 m bottle held low).
HELD_REACH_M = 0.3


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

    def _distance(self, uid: int, point: np.ndarray) -> float:
        """m: from ``point`` to the nearest corner-clamped point of body ``uid``'s bounding box."""
        lo, hi = (np.array(v) for v in p.getAABB(uid, physicsClientId=self.client))
        return float(np.linalg.norm(point - np.clip(point, lo, hi)))

    def disturbed(self, uid: int) -> None:
        """Something other than the physics moved body ``uid``: it must come to rest again."""
        self.rest[uid] = 0

    def count_rest(self, free: list[int]) -> None:
        """After a dynamic tick: count, for each free object's body id in ``free``, the consecutive dynamic
        ticks it has ended at rest; an object not free (held) starts from 0 when it is free again."""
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
        joints = p.getJointStates(robot, arm, physicsClientId=c)
        q0, qdot0 = [s[0] for s in joints], [s[1] for s in joints]
        before = p.getLinkStates(robot, self.links, computeForwardKinematics=True, physicsClientId=c)
        qdot = self.arm.commanded.copy()
        q = np.asarray(q0) + qdot * self.dt
        within = np.clip(q, gen3.GEN3_LOWER, gen3.GEN3_UPPER)
        qdot[within != q] = 0.0  # stopped at a hard limit, as the joint's limit constraint would stop it
        p.resetJointStatesMultiDof(robot, arm, targetValues=[[float(a)] for a in within],
                                   targetVelocities=[[float(w)] for w in qdot], physicsClientId=c)
        after = p.getLinkStates(robot, self.links, computeLinkVelocity=held is not None,
                                computeForwardKinematics=True, physicsClientId=c)
        (p0, r0), (p1, r1) = _frames(before, 4), _frames(after, 4)
        turned = _angles(r0, r1)
        moved = float(np.max(np.linalg.norm(p1 - p0, axis=1) + turned * self.extent))
        held_before = None
        if held is not None:
            i = self.links.index(held.link)
            a, b = before[i], after[i]
            # The held object turns with its link; its reach is from the link's COM frame (the constraint's).
            moved = max(moved, float(np.linalg.norm(np.subtract(b[0], a[0]))) + float(turned[i]) * held.reach_m)
            held_before = (p.getBasePositionAndOrientation(held.uid, physicsClientId=c),
                           p.getBaseVelocity(held.uid, physicsClientId=c))
            pos, orn = p.multiplyTransforms(b[0], b[1], held.position, held.orientation)
            p.resetBasePositionAndOrientation(held.uid, pos, orn, physicsClientId=c)
            # With the hand's velocity at the object's centre: a dynamic tick after this one starts with the
            # constraint satisfied and the object at rest relative to the hand.
            omega = np.array(b[7])
            linear = np.array(b[6]) + np.cross(omega, np.subtract(pos, b[0]))
            p.resetBaseVelocity(held.uid, linear.tolist(), omega.tolist(), physicsClientId=c)
        if self._clear(self.settings.contact_margin_m + moved, free, held):
            return True
        p.resetJointStatesMultiDof(robot, arm, targetValues=[[a] for a in q0], targetVelocities=[[w] for w in qdot0],
                                   physicsClientId=c)
        if held is not None and held_before is not None:
            (pos, orn), (lin, ang) = held_before
            p.resetBasePositionAndOrientation(held.uid, pos, orn, physicsClientId=c)
            p.resetBaseVelocity(held.uid, lin, ang, physicsClientId=c)
        return False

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
