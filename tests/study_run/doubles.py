"""Test doubles for the running half: a kinematic World and a minimal policy, on the real base classes.

The kinematic world integrates the commanded velocity exactly (no physics), succeeds when the end effector
comes within ``success_radius_m`` of ``scene.target`` with the gripper closed, and records every call in
``calls`` so tests can check the order (``stop`` before anything else on an exception).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from study.worlds.base import Observation, TaskState, TaskStatus, World, WorldCommand
from vosa.assistance import AssistanceConfig, AssistanceInput, AssistanceOutput, AssistancePolicy, Diagnostics
from vosa.camera import CameraIntrinsics, RGBDFrame
from vosa.joystick import GripperAction


@dataclass
class FakeScene:
    """target: (3,) metres, where the task succeeds (gripper closed within the radius)."""

    target: tuple[float, float, float] = (0.6, 0.0, 0.2)
    start: tuple[float, float, float] = (0.5, 0.0, 0.2)


class KinematicWorld(World):
    """Integrates velocity commands at ``control_rate_hz``; simulated clock; records its calls."""

    def __init__(self, control_rate_hz: float = 10.0, success_radius_m: float = 0.01, fail_at_s: float | None = None):
        self.control_rate_hz = control_rate_hz
        self.success_radius_m = success_radius_m
        self.fail_at_s = fail_at_s
        self.calls: list[str] = []
        self.commands: list[WorldCommand] = []
        self.frames_requested: list[float] = []
        self.stops = 0

    def reset(self, scene: Any, *, seed: int | None = None, time_limit_s: float | None = None) -> Observation:
        self.calls.append("reset")
        self.scene = scene
        self.seed, self.time_limit_s = seed, time_limit_s
        self.t = 0.0
        self.ticks = 0
        self.x = np.array(scene.start, dtype=float)
        self.closed = False
        return self._obs(None)

    def _obs(self, frame: RGBDFrame | None) -> Observation:
        return Observation(self.t, self.x.copy(), np.array([0.0, 0.0, 0.0, 1.0]), self.closed, frame=frame)

    def _frame(self) -> RGBDFrame:
        """A 2x2 empty frame: the loop only passes it on, so its content does not matter here."""
        return RGBDFrame(np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2), np.float32),
                         CameraIntrinsics(2, 2, 1.0, 1.0, 1.0, 1.0), np.eye(4), time=self.t)  # fmt: skip

    def step(self, command: WorldCommand, want_frame: bool = False) -> Observation:
        self.calls.append("step")
        self.commands.append(command)
        self.ticks += 1
        self.x = self.x + np.asarray(command.velocity) / self.control_rate_hz
        # An integer tick count keeps the clock exact: 30 ticks at 30 Hz are 1.0 s, not 0.99999.
        self.t = self.ticks / self.control_rate_hz
        if command.gripper is GripperAction.CLOSE:
            self.closed = True
        elif command.gripper is GripperAction.OPEN:
            self.closed = False
        if want_frame:
            self.frames_requested.append(self.t)
        return self._obs(self._frame() if want_frame else None)

    def status(self) -> TaskStatus:
        self.calls.append("status")
        if self.fail_at_s is not None and self.t >= self.fail_at_s - 1e-9:
            return TaskStatus(TaskState.FAILURE, "tipped: can 60 deg")
        near = np.linalg.norm(self.x - np.asarray(self.scene.target)) <= self.success_radius_m
        return TaskStatus(TaskState.SUCCESS if near and self.closed else TaskState.RUNNING)

    def stop(self) -> None:
        self.calls.append("stop")
        self.stops += 1


def diagnostics(**fields: Any) -> Diagnostics:
    """Real ``Diagnostics`` of a treatment with no goals (phase "grasping", alpha 0); ``fields`` override."""
    values: dict[str, Any] = dict(phase="grasping", alpha=0.0, predicted_index=None, predicted_goal=None,
                                  goals=np.zeros((0, 3)), confidences=np.zeros(0), u_h=np.zeros(3), u_r=np.zeros(3),
                                  u=np.zeros(3))  # fmt: skip
    values.update(fields)
    return Diagnostics(**values)


class TeleopPolicy(AssistancePolicy):
    """Teleop: velocity = u_h x speed, the human's gripper command passed through; optional failure injection.

    A real ``AssistancePolicy`` (its ``wants_frame`` default included) with its own ``step``: ``needs_frames``
    asks the loop for frames without any perception behind them; ``frames_seen`` records the times they came.
    """

    treatment = "teleop"

    def __init__(self, speed_m_s: float = 0.05, needs_frames: bool = False, raise_at_tick: int | None = None):
        super().__init__(AssistanceConfig(speed_m_s=speed_m_s), None, has_placing=True)
        self.speed_m_s = speed_m_s
        self.needs_frames = needs_frames
        self.raise_at_tick = raise_at_tick
        self.frames_seen: list[float] = []
        self.ticks = 0

    def reset(self) -> None:
        super().reset()
        self.ticks = 0

    def wants_frame(self, time: float, ee_position: np.ndarray | None = None) -> bool:
        return self.needs_frames

    def step(self, inp: AssistanceInput) -> AssistanceOutput:
        self.ticks += 1
        if self.raise_at_tick is not None and self.ticks >= self.raise_at_tick:
            raise RuntimeError("policy blew up")
        if inp.frame is not None:
            self.frames_seen.append(inp.time)
        u_h = np.asarray(inp.human.direction, dtype=float)
        return AssistanceOutput(u_h * self.speed_m_s, inp.human.gripper, False, diagnostics(u_h=u_h, u=u_h))
