"""Test doubles for the running half: a spy on the kinematic world, its scenes, and a minimal policy.

``SpyWorld`` is study.worlds.kinematic's ``KinematicWorld`` (its motion, speed cap, gripper and success rule)
that also records every call in ``calls`` (so tests can check the order: ``stop`` before anything else on an
exception), the commands it was given, the clock of every frame asked for, the seed and time limit of its last
``reset``, and can report a failure from a given time. ``reach_scene`` builds the real ``KinematicScene`` the tests
run: reach ``target`` from ``start`` and close the gripper there, seen by a tiny wrist camera.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from study.worlds.base import Observation, TaskState, TaskStatus, WorldCommand
from study.worlds.kinematic import KinematicScene, KinematicWorld, WristCamera
from vosa.assistance import AssistanceConfig, AssistanceInput, AssistanceOutput, AssistancePolicy, Diagnostics
from vosa.camera import CameraIntrinsics
from vosa.synthetic import TableScene, level_pose

START = (0.5, 0.0, 0.2)
TARGET = (0.6, 0.0, 0.2)
SUCCESS_RADIUS_M = 0.01
FAILURE_REASON = "tipped: can 60 deg"
# An empty table seen at 8x6 px: the loop only passes frames on, so a real but cheap one is enough.
CAMERA = WristCamera(TableScene(), CameraIntrinsics.d435i_color(8, 6), level_pose(START))


def reach_scene(start: tuple[float, float, float] = START, target: tuple[float, float, float] = TARGET,
          objects: dict[str, np.ndarray] | None = None) -> KinematicScene:
    """The tests' task: from ``start`` (3,) close the gripper within 1 cm of ``target`` (3,); metres, base frame.

    objects: name -> (3,) position, laid on the table as well (none by default).
    """
    made = KinematicScene.reach_and_close(start, target, SUCCESS_RADIUS_M, camera=CAMERA)
    made.objects = {k: np.asarray(v, dtype=float) for k, v in (objects or {}).items()}
    return made


class SpyWorld(KinematicWorld):
    """The kinematic world, recording its calls, commands and frame requests; fails from ``fail_at_s`` (s)."""

    def __init__(self, control_rate_hz: float = 10.0, fail_at_s: float | None = None) -> None:
        super().__init__(control_rate_hz)
        self.fail_at_s = fail_at_s
        self.calls: list[str] = []
        self.commands: list[WorldCommand] = []
        self.frames_requested: list[float] = []
        self.seed: int | None = None
        self.time_limit_s: float | None = None

    def reset(self, scene: object, *, seed: int | None = None, time_limit_s: float | None = None) -> Observation:
        self.calls.append("reset")
        self.seed, self.time_limit_s = seed, time_limit_s
        return super().reset(scene, seed=seed, time_limit_s=time_limit_s)

    def step(self, command: WorldCommand, want_frame: bool = False) -> Observation:
        self.calls.append("step")
        self.commands.append(command)
        observation = super().step(command, want_frame)
        if want_frame:
            self.frames_requested.append(self.time)
        return observation

    def status(self) -> TaskStatus:
        self.calls.append("status")
        if self.fail_at_s is not None and self.time >= self.fail_at_s - 1e-9:
            return TaskStatus(TaskState.FAILURE, FAILURE_REASON)
        return super().status()

    def stop(self) -> None:
        self.calls.append("stop")
        super().stop()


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
