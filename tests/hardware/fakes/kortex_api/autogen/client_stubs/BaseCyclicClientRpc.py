"""Fake BaseCyclicClient: RefreshFeedback with Kortex's units (metres, degrees, actuator angles in [0, 360))."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from kortex_api.autogen.messages import BaseCyclic_pb2, Common_pb2
from kortex_api.RouterClient import RouterClient, RouterClientSendOptions


class BaseCyclicClient:
    def __init__(self, router: RouterClient) -> None:
        self.router = router

    def RefreshFeedback(self, deviceId: int = 0, options: RouterClientSendOptions | None = None) -> Any:
        robot = self.router.robot
        robot.require_session()
        robot.record("RefreshFeedback", None, options)
        with robot._lock:
            pose = robot.tool_pose()
            angles = Rotation.from_matrix(pose[:3, :3]).as_euler("xyz", degrees=True)
            fb = BaseCyclic_pb2.Feedback()
            b = fb.base
            b.active_state = Common_pb2.ArmState.Value(robot.arm_state)
            b.fault_bank_a = int(robot.fault_bank_a)
            b.tool_pose_x, b.tool_pose_y, b.tool_pose_z = (float(v) for v in pose[:3, 3])
            b.tool_pose_theta_x, b.tool_pose_theta_y, b.tool_pose_theta_z = (float(v) for v in angles)
            for qi, vi in zip(np.degrees(robot.q) % 360.0, np.degrees(robot.qdot), strict=True):
                fb.actuators.add(position=float(qi), velocity=float(vi))
            fb.interconnect.gripper_feedback.motor.add(position=float(robot.gripper * 100.0))
        return fb
