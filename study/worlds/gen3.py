"""Our Kinova Gen3 7-DoF model: published kinematics, a URDF generated in code, and pure-numpy kinematics.

Everything here is written by us from Kinova's published joint origins and limits (their description is
BSD-3; none of its files are used). The URDF uses primitive shapes only (cylinders and boxes) and adds a
two-finger parallel gripper (Robotiq-2F-85-like, 0.085 m stroke), a tool centre point (TCP) link between
the finger pads and a wrist camera link in the OpenCV optical convention (x right, y down, z forward).

Frames (all right-handed, metres):
- base: the robot's base, origin at the base of joint 1, z up.
- flange (``end_effector_link``): Kinova's tool frame on the bracelet, z pointing out of the wrist.
- tcp: ``GEN3_TCP_OFFSET`` along the flange z, centred between the finger pads.
- camera: ``GEN3_CAMERA_MOUNT`` on the flange (the authors' mount), optical axis along the flange z.

The numpy functions (``gen3_forward_kinematics``, ``gen3_jacobian``, ``gen3_inverse_kinematics``) use the
same numbers as the URDF, so the simulation and the hardware world agree on every pose.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np

from study.worlds.gripper import GEN3_GRIPPER
from vosa.arrays import norm

PI = math.pi


@dataclass(frozen=True)
class JointSpec:
    """One arm joint: origin in the parent link's frame (xyz metres, rpy radians), limits, speed, child mass."""

    name: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    lower: float | None  # None: continuous
    upper: float | None
    velocity: float  # rad/s
    child_mass: float  # kg


# Kinova's published Gen3 7-DoF joint origins; every joint turns about its child link's local z. Limits of
# joints 2, 4 and 6: Kinova's user guide (+-128.9, +-147.8, +-120.3 degrees), tighter than the URDF's
# +-2.41 / 2.66 / 2.23 rad, so that a motion the simulation allows is one the real arm's firmware allows.
GEN3_JOINTS: tuple[JointSpec, ...] = (
    JointSpec("joint_1", "shoulder_link", (0.0, 0.0, 0.15643), (PI, 0.0, 0.0), None, None, 1.3963, 1.377),
    JointSpec("joint_2", "half_arm_1_link", (0.0, 0.005375, -0.12838), (PI / 2, 0.0, 0.0), -2.24, 2.24, 1.3963, 1.163),
    JointSpec("joint_3", "half_arm_2_link", (0.0, -0.21038, -0.006375), (-PI / 2, 0.0, 0.0), None, None, 1.3963, 1.163),
    JointSpec("joint_4", "forearm_link", (0.0, 0.006375, -0.21038), (PI / 2, 0.0, 0.0), -2.57, 2.57, 1.3963, 0.930),
    JointSpec(
        "joint_5", "spherical_wrist_1_link", (0.0, -0.20843, -0.006375), (-PI / 2, 0.0, 0.0), None, None, 1.2218, 0.678
    ),
    JointSpec(
        "joint_6", "spherical_wrist_2_link", (0.0, 0.00017505, -0.10593), (PI / 2, 0.0, 0.0), -2.09, 2.09, 1.2218, 0.678
    ),
    JointSpec("joint_7", "bracelet_link", (0.0, -0.10593, -0.00017505), (-PI / 2, 0.0, 0.0), None, None, 1.2218, 0.500),
)
# Fixed joint from the bracelet to Kinova's tool frame (the flange).
GEN3_TOOL_XYZ = (0.0, 0.0, -0.061525)
GEN3_TOOL_RPY = (PI, 0.0, 0.0)
GEN3_BASE_MASS = 1.697

# Joint limits for the 7 arm joints (radians); continuous joints get +-inf.
GEN3_LOWER = np.array([-np.inf if j.lower is None else j.lower for j in GEN3_JOINTS])
GEN3_UPPER = np.array([np.inf if j.upper is None else j.upper for j in GEN3_JOINTS])
GEN3_MAX_JOINT_SPEED = np.array([j.velocity for j in GEN3_JOINTS])

# Kinova's "Home" configuration (0, 15, 180, 230, 0, 55, 90 degrees), wrapped into the joint limits.
GEN3_HOME_Q = np.radians([0.0, 15.0, 180.0, -130.0, 0.0, 55.0, 90.0])

# The authors' reset (sensing) joint angles in degrees, as their task files send them to the arm.
AUTHORS_RESET_DEG = (287.87, 79.29, 152.622, 253.799, 281.052, 116.668, 90.08)


def wrap_joint_angles(q_deg: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Joint angles in degrees (Kinova's 0..360 readings) as radians in (-pi, pi], the range of our limits."""
    q = np.radians(np.asarray(q_deg, dtype=float))
    wrapped: np.ndarray = np.pi - np.mod(np.pi - q, 2.0 * np.pi)
    return wrapped

# Gripper geometry (flange frame: x the closing axis, z the tool axis), from study.worlds.gripper: the body from
# the flange, the fingers beyond it; the TCP between the finger pads, fingertip_reach_m short of the tips.
GRIPPER = GEN3_GRIPPER
GRIPPER_BODY_SIZE = GRIPPER.body_size_m  # x (closing axis), y, z in metres
GRIPPER_FINGER_LENGTH = GRIPPER.finger_length_m  # along the flange z, from the body's end
GRIPPER_FINGER_THICKNESS = GRIPPER.finger_thickness_m  # along the closing axis
GRIPPER_FINGER_WIDTH = GRIPPER.finger_width_m  # across the closing axis
GRIPPER_MAX_HALF_OPENING = GRIPPER.half_opening_m  # m: each finger's stroke
GRIPPER_MASS = GRIPPER.body_mass_kg
FINGER_MASS = GRIPPER.finger_mass_kg
GEN3_TCP_OFFSET = GRIPPER.tcp_offset_m

# The authors' camera mount on the tool (flange) frame: rotation diag(-1, -1, 1), translation in metres.
# The eye sits 5.6 cm beside the gripper body (half-width 2.75 cm), so no robot geometry encloses it.
GEN3_CAMERA_MOUNT = np.array(
    [
        [-1.0, 0.0, 0.0, 0.038],
        [0.0, -1.0, 0.0, 0.05639],
        [0.0, 0.0, 1.0, 0.03195],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


LINK_RADII = {
    "base_link": 0.055,
    "shoulder_link": 0.052,
    "half_arm_1_link": 0.048,
    "half_arm_2_link": 0.048,
    "forearm_link": 0.044,
    "spherical_wrist_1_link": 0.04,
    "spherical_wrist_2_link": 0.04,
    "bracelet_link": 0.042,
}


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF roll-pitch-yaw (radians) as a 3x3 rotation: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """Inverse of ``rpy_matrix`` (radians)."""
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:
        roll, yaw = math.atan2(-r[1, 2], r[1, 1]), 0.0
    return roll, pitch, yaw


def _origin(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rpy)
    t[:3, 3] = xyz
    return t


_JOINT_ORIGINS = [_origin(j.xyz, j.rpy) for j in GEN3_JOINTS]
_TOOL_ORIGIN = _origin(GEN3_TOOL_XYZ, GEN3_TOOL_RPY)


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    t[0, 0], t[0, 1], t[1, 0], t[1, 1] = c, -s, s, c
    return t


def tcp_from_flange(offset: float = GEN3_TCP_OFFSET) -> np.ndarray:
    """flange_T_tcp: the TCP ``offset`` metres along the flange z."""
    t = np.eye(4)
    t[2, 3] = offset
    return t


def gen3_joint_frames(q: np.ndarray) -> list[np.ndarray]:
    """base_T_link for links 1..7 (each joint's frame after its rotation) and, last, base_T_flange (8 in all)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (7,):
        raise ValueError(f"expected 7 joint angles, got shape {q.shape}")
    frames = []
    t = np.eye(4)
    for origin, angle in zip(_JOINT_ORIGINS, q, strict=True):
        t = t @ origin @ _rz(float(angle))
        frames.append(t)
    frames.append(t @ _TOOL_ORIGIN)
    return frames


def gen3_forward_kinematics(q: np.ndarray, tool: np.ndarray | None = None) -> np.ndarray:
    """base_T_flange (4x4, metres) for joint angles ``q`` (7,) radians, from Kinova's published origins.

    ``tool``: an optional flange_T_tool (e.g. ``tcp_from_flange()`` or ``GEN3_CAMERA_MOUNT``) appended.
    """
    t = gen3_joint_frames(q)[-1]
    return t if tool is None else t @ tool


def gen3_jacobian(q: np.ndarray, tool: np.ndarray | None = None) -> np.ndarray:
    """The 6x7 geometric Jacobian at the tool point (rows: linear m/s, angular rad/s; base frame)."""
    frames = gen3_joint_frames(q)
    end = frames[-1] if tool is None else frames[-1] @ tool
    p = end[:3, 3]
    jac = np.zeros((6, 7))
    for i, f in enumerate(frames[:7]):
        z = f[:3, 2]
        jac[:3, i] = np.cross(z, p - f[:3, 3])
        jac[3:, i] = z
    return jac


def rotation_error(r_desired: np.ndarray, r_actual: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) radians, base frame, that rotates ``r_actual`` onto ``r_desired``."""
    r = r_desired @ r_actual.T
    # The arm's controller calls this every tick: Python floats for the nine entries, with np.trace's order
    # of the sum ((r00 + r11) + r22), give numpy's values bit for bit at a fraction of its cost.
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r.tolist()
    cos = max(-1.0, min(1.0, (r00 + r11 + r22 - 1.0) / 2.0))
    angle = math.acos(cos)
    axis = np.array([r21 - r12, r02 - r20, r10 - r01])
    s = norm(axis)
    if s < 1e-9:
        if angle < 1e-6:
            return np.zeros(3)
        # 180 degrees: the axis is the eigenvector of r with eigenvalue 1.
        w, v = np.linalg.eigh((r + r.T) / 2.0)
        rotvec: np.ndarray = v[:, int(np.argmax(w))] * angle
    else:
        rotvec = axis / s * angle
    return rotvec


# The sensing pose: the authors' reset angles, and the tool orientation they give (the tool axis, flange z,
# along base +x and level within about 1 degree; the fingers close along base y; flange y points up). The
# authors' twists carry no rotation, so this orientation is held for the whole task.
GEN3_SENSING_Q = wrap_joint_angles(AUTHORS_RESET_DEG)
LEVEL_TOOL_ROTATION = gen3_forward_kinematics(GEN3_SENSING_Q)[:3, :3]
# The elbow (joint 4) must stay bent by at least this much to the side it is bent at the sensing pose: a
# straight elbow is singular, and an arm stretched through it folds the other way and drops what it holds.
GEN3_ELBOW_MIN_BEND_RAD = 0.35


def gen3_working_limits(sensing_q: np.ndarray = GEN3_SENSING_Q) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint limits (7,) rad for the task: Kinova's limits, with the elbow kept bent to the
    side it is bent in ``sensing_q`` by at least ``GEN3_ELBOW_MIN_BEND_RAD``."""
    lower, upper = GEN3_LOWER.copy(), GEN3_UPPER.copy()
    if sensing_q[3] < 0:
        upper[3] = -GEN3_ELBOW_MIN_BEND_RAD
    else:
        lower[3] = GEN3_ELBOW_MIN_BEND_RAD
    return lower, upper


@dataclass(frozen=True, eq=False)
class IKSolution:
    """The closest damped-least-squares solution found: joint angles (7,) rad, within the working limits,
    and its residuals: position (m) and orientation (rad) from the asked pose."""

    q: np.ndarray
    position_error_m: float
    rotation_error_rad: float

    @property
    def reached(self) -> bool:
        """Within 1 mm and 0.01 rad of the asked pose."""
        return self.position_error_m <= 1e-3 and self.rotation_error_rad <= 1e-2


class ClosestPoseOptions(TypedDict, total=False):
    """``gen3_closest_pose``'s keyword options, for the functions that pass them on."""

    rotation: np.ndarray
    q0: np.ndarray
    tool: np.ndarray | None
    iterations: int
    tolerance: float


def gen3_closest_pose(
    position: np.ndarray,
    rotation: np.ndarray = LEVEL_TOOL_ROTATION,
    q0: np.ndarray = GEN3_SENSING_Q,
    tool: np.ndarray | None = None,
    iterations: int = 300,
    tolerance: float = 1e-5,
) -> IKSolution:
    """Damped least squares from ``q0`` toward the tool at ``position`` (3,) m with ``rotation`` (3x3), base
    frame, within ``gen3_working_limits(q0)`` (clamped each step). For an unreachable pose the residuals say
    only that it was not reached (the iteration may wander); ``gen3_reach_shortfall`` measures how far out
    it is. The orientation error is weighted 10x over the position error (rad against m).
    """
    tool = tcp_from_flange() if tool is None else tool
    lower, upper = gen3_working_limits(np.asarray(q0, dtype=float))
    q = np.clip(np.asarray(q0, dtype=float).copy(), lower + 1e-3, upper - 1e-3)
    target = np.asarray(position, dtype=float)
    err = np.zeros(6)
    weight = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])
    for _ in range(iterations):
        t = gen3_forward_kinematics(q, tool)
        err[:3] = target - t[:3, 3]
        err[3:] = rotation_error(rotation, t[:3, :3])
        if np.linalg.norm(err[:3]) < tolerance and np.linalg.norm(err[3:]) < tolerance * 10:
            break
        jac = gen3_jacobian(q, tool) * weight[:, None]
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err * weight)
        step_norm = np.linalg.norm(step)
        if step_norm > 0.3:  # keep each step inside the linear region
            step *= 0.3 / step_norm
        q = np.clip(q + step, lower + 1e-3, upper - 1e-3)
    t = gen3_forward_kinematics(q, tool)
    return IKSolution(
        q,
        float(np.linalg.norm(target - t[:3, 3])),
        float(np.linalg.norm(rotation_error(rotation, t[:3, :3]))),
    )


def gen3_reach_shortfall(
    position: np.ndarray,
    rotation: np.ndarray = LEVEL_TOOL_ROTATION,
    q0: np.ndarray = GEN3_SENSING_Q,
    tool: np.ndarray | None = None,
    steps: int = 10,
) -> float:
    """How far (m) ``position`` (3,) lies beyond the reach with ``rotation`` held: 0 when reachable, else the
    distance from it to the farthest reachable point on the straight line from the tool's position at ``q0``
    (bisection, ``steps`` halvings, each solve warm-started from the last reachable one)."""
    target = np.asarray(position, dtype=float)
    first = gen3_closest_pose(target, rotation, q0, tool)
    if first.reached:
        return 0.0
    tool_m = tcp_from_flange() if tool is None else tool
    start = gen3_forward_kinematics(np.asarray(q0, dtype=float), tool_m)[:3, 3]
    lo, hi, q = 0.0, 1.0, np.asarray(q0, dtype=float)
    for _ in range(steps):
        mid = (lo + hi) / 2.0
        sol = gen3_closest_pose(start + mid * (target - start), rotation, q, tool)
        if sol.reached:
            lo, q = mid, sol.q
        else:
            hi = mid
    return float((1.0 - lo) * np.linalg.norm(target - start))


def gen3_inverse_kinematics(position: np.ndarray, **closest_pose_options: Unpack[ClosestPoseOptions]) -> np.ndarray:
    """Joint angles (7,) radians putting the tool at ``position`` (3,) m with ``rotation`` (3x3), base frame.

    ``gen3_closest_pose`` (its keyword options: rotation, q0, tool, ...). Raises ValueError when the pose is not
    reached within 1 mm / 0.01 rad (out of reach with this orientation).
    """
    sol = gen3_closest_pose(position, **closest_pose_options)
    if not sol.reached:
        raise ValueError(
            f"pose {np.round(np.asarray(position, dtype=float), 3).tolist()} not reachable with this orientation "
            f"(residual {sol.position_error_m * 1000:.1f} mm, {math.degrees(sol.rotation_error_rad):.1f} deg)"
        )
    return sol.q


# ---------------------------------------------------------------- URDF generation


def _fmt(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _cylinder_along(d: np.ndarray) -> tuple[tuple[float, float, float], float]:
    """rpy rotating a URDF cylinder's z axis onto direction ``d``, and the segment's length."""
    length = float(np.linalg.norm(d))
    z = d / length
    # Any orthonormal frame with z along d; pick x perpendicular to z.
    # A segment along +z gets the identity: pybullet expresses calculateJacobian in the base link's inertial
    # frame, which must therefore coincide with the base frame.
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return matrix_rpy(np.column_stack([x, y, z])), length


def _inertial(mass: float, xyz: np.ndarray, rpy: tuple[float, float, float], radius: float, length: float) -> str:
    # Solid cylinder about its own axes: pybullet reads the diagonal in the inertial frame.
    ixx = mass * (3 * radius**2 + length**2) / 12.0
    izz = mass * radius**2 / 2.0
    return (
        f'<inertial><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{ixx:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>'
    )


def _box_inertial(mass: float, xyz: tuple[float, float, float], size: tuple[float, float, float]) -> str:
    sx, sy, sz = size
    return (
        f'<inertial><origin xyz="{_fmt(xyz)}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{mass * (sy**2 + sz**2) / 12:.6g}" ixy="0" ixz="0" iyy="{mass * (sx**2 + sz**2) / 12:.6g}" '
        f'iyz="0" izz="{mass * (sx**2 + sy**2) / 12:.6g}"/></inertial>'
    )


def _shape(
    tag: str, geometry: str, xyz: np.ndarray | tuple[float, float, float], rpy: tuple[float, float, float],
    colour: str | None,
) -> str:
    material = f'<material name="{colour}"/>' if colour else ""
    return f'<{tag}><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><geometry>{geometry}</geometry>{material}</{tag}>'


def _segment_link(name: str, mass: float, segment: np.ndarray, radius: float, colour: str) -> str:
    """A link drawn as one cylinder from its origin to ``segment`` (the next joint's origin)."""
    rpy, length = _cylinder_along(segment)
    mid = segment / 2.0
    geom = f'<cylinder radius="{radius}" length="{length:.9g}"/>'
    return (
        f'<link name="{name}">{_inertial(mass, mid, rpy, radius, length)}'
        f"{_shape('visual', geom, mid, rpy, colour)}{_shape('collision', geom, mid, rpy, None)}</link>"
    )


def _dummy_link(name: str) -> str:
    # A tiny mass keeps pybullet from giving a massless link the default 1 kg; origin at the link frame
    # so that pybullet's centre-of-mass frame and the link frame coincide (calculateJacobian uses the COM).
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="0.001"/>'
        f'<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>'
    )


def gen3_urdf() -> str:
    """The URDF text of the Gen3 7-DoF with gripper, TCP and camera links (primitive shapes)."""
    parts = [
        '<?xml version="1.0"?>',
        '<robot name="kinova_gen3_vosa">',
        '<material name="arm"><color rgba="0.75 0.76 0.78 1"/></material>',
        '<material name="dark"><color rgba="0.12 0.12 0.13 1"/></material>',
        '<material name="camera"><color rgba="0.25 0.25 0.3 1"/></material>',
    ]
    names = ["base_link"] + [j.child for j in GEN3_JOINTS]
    masses = [GEN3_BASE_MASS] + [j.child_mass for j in GEN3_JOINTS]
    next_origins = [np.array(j.xyz) for j in GEN3_JOINTS] + [np.array(GEN3_TOOL_XYZ)]
    for name, mass, seg in zip(names, masses, next_origins, strict=True):
        parts.append(_segment_link(name, mass, seg, LINK_RADII[name], "arm"))
    for j, parent in zip(GEN3_JOINTS, names[:-1], strict=True):
        kind = "continuous" if j.lower is None else "revolute"
        limit = (
            f'<limit effort="39" velocity="{j.velocity}"/>'
            if j.lower is None
            else f'<limit lower="{j.lower}" upper="{j.upper}" effort="39" velocity="{j.velocity}"/>'
        )
        parts.append(
            f'<joint name="{j.name}" type="{kind}"><parent link="{parent}"/><child link="{j.child}"/>'
            f'<origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/><axis xyz="0 0 1"/>{limit}</joint>'
        )
    # Flange carries the gripper body (a box from the flange along +z).
    bx, by, bz = GRIPPER_BODY_SIZE
    body = f'<box size="{bx} {by} {bz}"/>'
    body_xyz = (0.0, 0.0, bz / 2.0)
    cam_box = '<box size="0.09 0.025 0.025"/>'
    # The camera housing sits behind the eye (negative optical z) so nothing is in front of the near plane.
    cam_xyz = GEN3_CAMERA_MOUNT[:3, 3] - np.array([0.0, 0.0, 0.0135])
    parts.append(
        f'<link name="end_effector_link">{_box_inertial(GRIPPER_MASS, body_xyz, GRIPPER_BODY_SIZE)}'
        f"{_shape('visual', body, body_xyz, (0, 0, 0), 'dark')}{_shape('collision', body, body_xyz, (0, 0, 0), None)}"
        f"{_shape('visual', cam_box, cam_xyz, (0, 0, 0), 'camera')}</link>"
    )
    parts.append(
        f'<joint name="end_effector" type="fixed"><parent link="bracelet_link"/><child link="end_effector_link"/>'
        f'<origin xyz="{_fmt(GEN3_TOOL_XYZ)}" rpy="{_fmt(GEN3_TOOL_RPY)}"/></joint>'
    )
    fl, ft, fw = GRIPPER_FINGER_LENGTH, GRIPPER_FINGER_THICKNESS, GRIPPER_FINGER_WIDTH
    finger = f'<box size="{ft} {fw} {fl}"/>'
    for side, sign in (("left", 1.0), ("right", -1.0)):
        xyz = (sign * ft / 2.0, 0.0, fl / 2.0)
        parts.append(
            f'<link name="{side}_finger_link">{_box_inertial(FINGER_MASS, xyz, (ft, fw, fl))}'
            f"{_shape('visual', finger, xyz, (0, 0, 0), 'dark')}{_shape('collision', finger, xyz, (0, 0, 0), None)}"
            "</link>"
        )
        parts.append(
            f'<joint name="{side}_finger_joint" type="prismatic"><parent link="end_effector_link"/>'
            f'<child link="{side}_finger_link"/><origin xyz="0 0 {bz}" rpy="0 0 0"/><axis xyz="{sign} 0 0"/>'
            f'<limit lower="0" upper="{GRIPPER_MAX_HALF_OPENING}" effort="60" velocity="0.15"/></joint>'
        )
    parts.append(_dummy_link("tcp_link"))
    parts.append(
        '<joint name="tcp" type="fixed"><parent link="end_effector_link"/><child link="tcp_link"/>'
        f'<origin xyz="0 0 {GEN3_TCP_OFFSET:.9g}" rpy="0 0 0"/></joint>'
    )
    parts.append(_dummy_link("camera_link"))
    mount_rpy = matrix_rpy(GEN3_CAMERA_MOUNT[:3, :3])
    parts.append(
        '<joint name="camera" type="fixed"><parent link="end_effector_link"/><child link="camera_link"/>'
        f'<origin xyz="{_fmt(GEN3_CAMERA_MOUNT[:3, 3])}" rpy="{_fmt(mount_rpy)}"/></joint>'
    )
    parts.append("</robot>")
    return "\n".join(parts)


def write_gen3_urdf(directory: str | None = None) -> str:
    """Write ``gen3_urdf()`` to a temporary file (pybullet loads URDFs from files) and return its path."""
    fd, path = tempfile.mkstemp(prefix="gen3_vosa_", suffix=".urdf", dir=directory)
    with os.fdopen(fd, "w") as f:
        f.write(gen3_urdf())
    return path
