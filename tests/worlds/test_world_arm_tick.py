"""The arm controller's per-tick arithmetic: numpy's values to the last bit (a changed bit changes the simulated
person's decisions and whole attempts of a pilot), and the joint-limit bands it checks, which follow the limits."""

from __future__ import annotations

import math

import numpy as np

from study.worlds import gen3
from study.worlds.sim_arm import JOINT_LIMIT_MARGIN, PINV_RCOND, ArmController, _pinv


def test_world_arm_pseudo_inverse_is_numpys_bit_for_bit():
    rng = np.random.default_rng(5)
    for i in range(200):
        a = rng.normal(size=(6, 7 - i % 7))
        if i % 4 == 0:  # rank-deficient: a row almost repeated, a direction dropped
            a[5] = a[4] * (1.0 + 1e-6)
        a = np.asfortranarray(a)  # the Jacobian's layout
        assert _pinv(a).tobytes() == np.linalg.pinv(a, rcond=PINV_RCOND).tobytes()
    assert _pinv(np.zeros((6, 0))).shape == (0, 6)  # every joint locked


def _numpy_rotation_error(r_desired: np.ndarray, r_actual: np.ndarray) -> np.ndarray:
    """rotation_error as numpy spells it (np.trace, np.linalg.norm), off the 180-degree case."""
    r = r_desired @ r_actual.T
    angle = math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0)))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = np.linalg.norm(axis)
    return np.zeros(3) if s < 1e-9 else axis / s * angle


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    """The rotation matrix of axis-angle ``rotvec`` (Rodrigues)."""
    angle = np.linalg.norm(rotvec)
    if angle == 0.0:
        return np.eye(3)
    k = np.array([[0.0, -rotvec[2], rotvec[1]], [rotvec[2], 0.0, -rotvec[0]], [-rotvec[1], rotvec[0], 0.0]]) / angle
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k


def test_world_rotation_error_is_numpys_bit_for_bit():
    rng = np.random.default_rng(6)
    for i in range(2000):
        # From far apart to the controller's fraction of a degree, and none at all.
        spread = (1.0, 0.01, 1e-4, 0.0)[i % 4]
        r_desired = gen3.gen3_forward_kinematics(rng.normal(size=7))[:3, :3]
        r_actual = _rotation(rng.normal(size=3) * spread) @ r_desired
        got = gen3.rotation_error(r_desired, r_actual)
        assert got.tobytes() == _numpy_rotation_error(r_desired, r_actual).tobytes()


def test_world_arm_locks_a_joint_at_the_limits_set_last():
    rng = np.random.default_rng(7)
    arm = ArmController.__new__(ArmController)
    arm.dt, arm.one_svd = 0.1, True
    q = rng.normal(size=7)
    arm.q_rest = q + rng.normal(size=7)
    jac, twist = rng.normal(size=(6, 7)), rng.normal(size=6)
    arm.limits = np.full(7, -10.0), np.full(7, 10.0)
    free, locked = arm._solve(jac, twist, q)
    assert not locked
    # New limits: the fastest-rising joint at its upper band now. The solve must check these, not the bands
    # of the limits before.
    joint = int(np.argmax(free))
    assert free[joint] > 0
    upper = np.full(7, 10.0)
    upper[joint] = q[joint] + JOINT_LIMIT_MARGIN
    arm.limits = np.full(7, -10.0), upper
    qdot, locked = arm._solve(jac, twist, q)
    assert locked and qdot[joint] == 0.0


def test_world_arm_with_every_joint_at_a_limit_stands_still_under_both_solves():
    # Every joint at its band, each pushed outward by the solve: all seven lock, and both solves command
    # nothing (the one-SVD solve raised IndexError here: an SVD of no columns has no largest value).
    rng = np.random.default_rng(11)
    q = rng.normal(size=7)
    jac, twist = rng.normal(size=(6, 7)), rng.normal(size=6)
    for one_svd in (True, False):
        arm = ArmController.__new__(ArmController)
        arm.dt, arm.one_svd = 0.1, one_svd
        arm.q_rest = q.copy()
        arm.limits = np.full(7, -10.0), np.full(7, 10.0)
        free, _ = arm._solve(jac, twist, q)
        lower = np.where(free < 0, q - JOINT_LIMIT_MARGIN, -10.0)
        upper = np.where(free > 0, q + JOINT_LIMIT_MARGIN, 10.0)
        arm.limits = lower, upper
        qdot, locked = arm._solve(jac, twist, q)
        assert locked
        assert not qdot.any()
