"""Our Gen3 model: the pybullet URDF and the numpy kinematics agree with Kinova's published transforms."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest

from study.worlds import gen3

CONFIGS = [
    np.zeros(7),
    gen3.GEN3_HOME_Q,
    np.array([0.3, -1.2, 2.0, 1.5, -0.7, 1.1, -2.5]),
    np.array([-2.0, 2.2, -1.0, -2.5, 3.0, -2.0, 0.4]),
    np.array([1.0, 0.5, math.pi, -2.0, 0.0, -0.6, math.pi / 2]),
]


@pytest.fixture(scope="module")
def robot():
    client = p.connect(p.DIRECT)
    path = gen3.write_gen3_urdf()
    try:
        body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    finally:
        os.unlink(path)
    links = {
        p.getJointInfo(body, i, physicsClientId=client)[12].decode(): i
        for i in range(p.getNumJoints(body, physicsClientId=client))
    }
    arm = [
        i
        for i in range(p.getNumJoints(body, physicsClientId=client))
        if p.getJointInfo(body, i, physicsClientId=client)[1].decode().startswith("joint_")
    ]
    yield client, body, links, arm
    p.disconnect(client)


def _link_pose(client: int, body: int, arm: list[int], link: int, q: np.ndarray) -> np.ndarray:
    for j, a in zip(arm, q, strict=True):
        p.resetJointState(body, j, float(a), physicsClientId=client)
    ls = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    t = np.eye(4)
    t[:3, :3] = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
    t[:3, 3] = ls[4]
    return t


def _published_fk(q: np.ndarray) -> np.ndarray:
    """Kinova's published chain written out independently: Trans(xyz) Rx(roll) Rz(q) per joint, then the tool."""
    origins = [
        ((0, 0, 0.15643), math.pi),
        ((0, 0.005375, -0.12838), math.pi / 2),
        ((0, -0.21038, -0.006375), -math.pi / 2),
        ((0, 0.006375, -0.21038), math.pi / 2),
        ((0, -0.20843, -0.006375), -math.pi / 2),
        ((0, 0.00017505, -0.10593), math.pi / 2),
        ((0, -0.10593, -0.00017505), -math.pi / 2),
    ]

    def rx(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def rz(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def tr(xyz: tuple[float, ...]) -> np.ndarray:
        t = np.eye(4)
        t[:3, 3] = xyz
        return t

    t = np.eye(4)
    for (xyz, roll), a in zip(origins, q, strict=True):
        t = t @ tr(xyz) @ rx(roll) @ rz(a)
    return t @ tr((0, 0, -0.061525)) @ rx(math.pi)


@pytest.mark.parametrize("q", CONFIGS, ids=range(len(CONFIGS)))
def test_world_fk_matches_pybullet_and_published_chain(robot, q):
    client, body, links, arm = robot
    published = _published_fk(q)
    ours = gen3.gen3_forward_kinematics(q)
    sim = _link_pose(client, body, arm, links["end_effector_link"], q)
    assert np.linalg.norm(ours[:3, 3] - published[:3, 3]) < 1e-9
    assert np.linalg.norm(sim[:3, 3] - published[:3, 3]) < 1e-3
    assert np.abs(sim[:3, :3] - published[:3, :3]).max() < 1e-3
    tcp = _link_pose(client, body, arm, links["tcp_link"], q)
    assert np.linalg.norm(tcp[:3, 3] - gen3.gen3_forward_kinematics(q, gen3.tcp_from_flange())[:3, 3]) < 1e-3
    cam = _link_pose(client, body, arm, links["camera_link"], q)
    assert np.abs(cam - gen3.gen3_forward_kinematics(q, gen3.GEN3_CAMERA_MOUNT)).max() < 1e-3


def test_world_home_pose_is_kinovas():
    # Kinova's Home (0, 15, 180, 230, 0, 55, 90 deg) puts the tool frame about 0.57 m forward, 0.43 m up,
    # pointing forward; with our 0.13 m TCP the TCP is at x ~ 0.587.
    t = gen3.gen3_forward_kinematics(gen3.GEN3_HOME_Q)
    assert t[:3, 3] == pytest.approx([0.457, 0.0013, 0.434], abs=2e-3)
    assert t[:3, 2] == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)


def test_world_jacobian_matches_finite_differences():
    q = CONFIGS[2]
    tool = gen3.tcp_from_flange()
    jac = gen3.gen3_jacobian(q, tool)
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        a = gen3.gen3_forward_kinematics(q + dq, tool)
        b = gen3.gen3_forward_kinematics(q - dq, tool)
        assert (a[:3, 3] - b[:3, 3]) / (2 * eps) == pytest.approx(jac[:3, i], abs=1e-6)
        # Angular column: the skew part of dR R^T.
        w = (a[:3, :3] - b[:3, :3]) / (2 * eps) @ gen3.gen3_forward_kinematics(q, tool)[:3, :3].T
        assert np.array([w[2, 1], w[0, 2], w[1, 0]]) == pytest.approx(jac[3:, i], abs=1e-6)


def test_world_ik_round_trip_and_unreachable():
    target = np.array([0.55, 0.3, 0.1])
    q = gen3.gen3_inverse_kinematics(target)  # from the sensing pose, the gripper held level
    t = gen3.gen3_forward_kinematics(q, gen3.tcp_from_flange())
    assert np.linalg.norm(t[:3, 3] - target) < 1e-3
    assert np.abs(t[:3, :3] - gen3.LEVEL_TOOL_ROTATION).max() < 1e-2
    lower, upper = gen3.gen3_working_limits()
    assert np.all(q >= lower) and np.all(q <= upper)
    with pytest.raises(ValueError, match="not reachable"):
        gen3.gen3_inverse_kinematics(np.array([1.2, 0.0, 0.1]))
    # How far out of reach a point is, along the line from the sensing pose: the reach at the table is about
    # 0.9 m from the base axis with the gripper level, so 1.0 m and 1.2 m are about 0.1 and 0.3 m out.
    far = gen3.gen3_reach_shortfall(np.array([1.2, 0.3, 0.05]))
    near = gen3.gen3_reach_shortfall(np.array([1.0, 0.3, 0.05]))
    assert 0.2 < far < 0.4 and 0.03 < near < 0.2 and far - near == pytest.approx(0.2, abs=0.03)
    assert gen3.gen3_reach_shortfall(np.array([0.627, 0.314, 0.05])) == 0.0


def test_world_reset_pose_is_the_authors_and_level():
    # The authors' reset angles (Kinova's 0..360 readings) wrap into our joint ranges.
    q = gen3.wrap_joint_angles(gen3.AUTHORS_RESET_DEG)
    assert np.degrees(q) == pytest.approx([-72.13, 79.29, 152.622, -106.201, -78.948, 116.668, 90.08], abs=1e-6)
    np.testing.assert_array_equal(q, gen3.GEN3_SENSING_Q)
    assert np.all(q > gen3.GEN3_LOWER) and np.all(q < gen3.GEN3_UPPER)
    flange = gen3.gen3_forward_kinematics(q)
    assert flange[:3, 3] == pytest.approx([0.151, 0.399, 0.088], abs=2e-3)
    # The tool axis (flange z) along base +x, level within 1.5 degrees; the fingers close along base y.
    assert math.degrees(math.acos(flange[0, 2])) < 1.5
    assert abs(math.degrees(math.asin(flange[2, 2]))) < 1.5
    assert flange[:3, 0] @ np.array([0.0, 1.0, 0.0]) > 0.999
    np.testing.assert_allclose(flange[:3, :3], gen3.LEVEL_TOOL_ROTATION)
    tcp = gen3.gen3_forward_kinematics(q, gen3.tcp_from_flange())
    assert tcp[:3, 3] == pytest.approx([0.28, 0.40, 0.09], abs=0.01)


def test_world_joint_limits_are_kinovas_user_guide():
    # Kinova's published limits for joints 2, 4 and 6 (+-128.9, +-147.8, +-120.3 degrees); the rest continuous.
    limits = {j.name: (j.lower, j.upper) for j in gen3.GEN3_JOINTS}
    assert limits["joint_2"] == (-2.24, 2.24)
    assert limits["joint_4"] == (-2.57, 2.57)
    assert limits["joint_6"] == (-2.09, 2.09)
    assert all(limits[f"joint_{i}"] == (None, None) for i in (1, 3, 5, 7))
    # The task keeps the elbow bent to the side it is bent at the sensing pose (away from the singularity).
    lower, upper = gen3.gen3_working_limits()
    assert gen3.GEN3_SENSING_Q[3] < 0 and upper[3] == -gen3.GEN3_ELBOW_MIN_BEND_RAD and lower[3] == -2.57
    # The URDF the simulation loads carries the same limits.
    root = ET.fromstring(gen3.gen3_urdf())
    urdf = {j.get("name"): j.find("limit") for j in root.iter("joint")}
    assert [float(urdf[f"joint_{i}"].get("upper")) for i in (2, 4, 6)] == [2.24, 2.57, 2.09]


def test_world_urdf_limits_gripper_and_camera():
    root = ET.fromstring(gen3.gen3_urdf())
    joints = {j.get("name"): j for j in root.iter("joint")}
    for spec in gen3.GEN3_JOINTS:
        j = joints[spec.name]
        assert j.get("type") == ("continuous" if spec.lower is None else "revolute")
        if spec.lower is not None:
            assert float(j.find("limit").get("lower")) == spec.lower
            assert float(j.find("limit").get("upper")) == spec.upper
    fingers = [j for j in joints.values() if j.get("type") == "prismatic"]
    assert len(fingers) == 2
    assert sum(float(f.find("limit").get("upper")) for f in fingers) == pytest.approx(0.085)
    masses = [float(link.find("inertial/mass").get("value")) for link in root.iter("link")]
    assert sum(masses[:8]) == pytest.approx(8.2, abs=0.2)
    assert "camera" in joints and "tcp" in joints
    # The camera eye is outside the gripper body (half-size 2.75 cm across the closing axis).
    assert abs(gen3.GEN3_CAMERA_MOUNT[1, 3]) > gen3.GRIPPER_BODY_SIZE[1] / 2 + 0.02
