"""The real robot: a Kinova Gen3 7-DoF through Kinova's Kortex Python API, with a wrist RealSense D435i (design 2.3).

Two layers:

- ``KinovaArm`` (study/worlds/kinova_arm.py): the Kortex connection, one call per thing the study needs.
- ``KinovaWorld``: the ``study.worlds.base.World`` the trial loop drives. ``step`` sends the twist (its norm
  capped at the protocol's speed), waits for the next control tick on the wall clock, reads the tool pose from
  cyclic feedback (and the arm's state: a fault or a lost link interrupts the attempt) and, when a frame is
  wanted, grabs the newest RealSense frame and composes base_T_camera = base_T_flange @ flange_T_camera (the
  hand-eye transform, relative to the flange), with the flange's pose at the frame's capture time. ``reset`` and
  Y move to the scene's sensing pose (``study.worlds.kinova_motion``). ``stop`` sends a zero twist and
  ``Stop``; it runs on every exit path (``close``, ``with``-block exit on an exception or Ctrl-C, interpreter
  exit) and from a watchdog thread when the control loop stalls. Task success on hardware is confirmed by the
  experimenter (a key, or ``confirm_success``); the last gripper release time is kept too.

The clock and the sleep are injectable, so the tests run this code unchanged against a fake ``kortex_api`` at
full speed.
"""

from __future__ import annotations

import atexit
import logging
import os
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from study.errors import UserError
from study.worlds.base import Observation, TaskState, TaskStatus, World, WorldCommand, WorldInterrupted
from study.worlds.hardware_common import (
    AUTHORS_FLANGE_T_CAMERA,
    Clock,
    Sleep,
    TaskKeys,
    TerminalTaskKeys,
    Watchdog,
    parse_transform,
)
from study.worlds.kinova_arm import (  # re-exported (__all__): the arm is part of this module's interface
    ENV_IP,
    ENV_PASSWORD,
    ENV_USERNAME,
    INSTALL_HINT,
    TCP_PORT,
    ArmFeedback,
    KinovaArm,
    KinovaConnection,
    load_kortex_api,
)
from study.worlds.kinova_motion import (
    AUTHORS_SENSING_JOINTS_DEG,
    SensingPoseMove,
    fault_line,
    interruption,
    kortex_errors,
)
from study.worlds.realsense import RealSenseCamera, RealSenseConfig
from vosa.camera import RGBDFrame, invert_transform
from vosa.joystick import GripperAction

if TYPE_CHECKING:
    from study.protocol import Protocol
    from study.scenes import Scene

log = logging.getLogger(__name__)

__all__ = ["ENV_IP", "ENV_PASSWORD", "ENV_SETTINGS", "ENV_USERNAME", "INSTALL_HINT", "TCP_PORT", "ArmFeedback",
           "KinovaArm", "KinovaConfig", "KinovaConnection", "KinovaWorld", "load_kortex_api", "make_kinova_world"]


@dataclass(frozen=True, eq=False)
class KinovaConfig:
    """How the world drives the arm. Units: Hz, m/s, seconds, deg/s.

    control_rate_hz: ticks per second of the wall clock (the protocol's). speed_m_s: the cap on the commanded
    linear speed (the protocol's end-effector speed, 5 cm/s). watchdog_timeout_s: stop the arm when no tick
    came for this long while it moves. home_action: None (default) to move to the scene's ``[sensing_pose]``
    joint angles (the authors' reset), or the name of a saved joint-angle action on the arm to run instead.
    backoff_velocity_m_s / backoff_s: the authors' back-off before that move (a twist toward -x and +z; the
    speed is ours, their reset does not state it). still_deg_s: the arm counts as still when no joint turns
    faster (Kortex refuses a joint move started earlier); settle_timeout_s: how long to wait for that.
    start_retries: how often a move refused with CONTROL_WRONG_STARTING_SPEED is settled and started again.
    home_timeout_s: give up waiting for the move. clear_faults_timeout_s: how long ``ClearFaults`` may take to
    leave the fault state. gripper_open / gripper_closed: position commands (0 .. 1). camera_pose_source:
    "feedback" (the arm's tool pose, minus its configured tool transform) or "fk" (our Gen3 forward kinematics
    of the actuator angles). flange_T_camera: the hand-eye transform (camera optical frame in the flange frame).
    orientation_gain_per_s: proportional hold of the orientation at reset (0 = off, as the authors: linear
    twist only), capped at max_angular_deg_s. clear_faults_on_reset: clear a fault before homing.
    """

    control_rate_hz: float = 10.0
    speed_m_s: float = 0.05
    watchdog_timeout_s: float = 0.5
    home_action: str | None = None
    backoff_velocity_m_s: tuple[float, float, float] = (-0.03, 0.0, 0.03)
    backoff_s: float = 3.0
    still_deg_s: float = 0.5
    settle_timeout_s: float = 3.0
    start_retries: int = 2
    home_timeout_s: float = 30.0
    clear_faults_timeout_s: float = 5.0
    gripper_open: float = 0.0
    gripper_closed: float = 1.0
    camera_pose_source: str = "feedback"
    flange_T_camera: np.ndarray = field(default_factory=lambda: AUTHORS_FLANGE_T_CAMERA.copy())
    orientation_gain_per_s: float = 0.0
    max_angular_deg_s: float = 10.0
    clear_faults_on_reset: bool = True

    def __post_init__(self) -> None:
        if self.control_rate_hz <= 0 or self.speed_m_s <= 0 or self.watchdog_timeout_s <= 0:
            raise UserError("kinova: control rate, speed and watchdog timeout must be positive")
        if self.speed_m_s > 0.5:
            raise UserError(f"kinova: speed {self.speed_m_s} m/s is above the Gen3's 0.5 m/s Cartesian limit")
        if self.camera_pose_source not in ("feedback", "fk"):
            raise UserError(f"kinova: camera pose source must be 'feedback' or 'fk', got {self.camera_pose_source!r}")
        if np.asarray(self.flange_T_camera).shape != (4, 4):
            raise UserError("kinova: the hand-eye transform must be a 4x4 matrix")
        if float(np.linalg.norm(self.backoff_velocity_m_s)) > 0.5 or self.backoff_s < 0:
            raise UserError("kinova: the back-off twist must stay under the Gen3's 0.5 m/s and last >= 0 s")


class KinovaWorld(World):
    """The Kinova Gen3 (and, optionally, the wrist RealSense) behind the ``World`` interface.

    Construction connects: the arm (``KinovaArm.connect``), reads its tool transform, starts the watchdog and
    opens the camera; if any step fails, what was opened is closed and the ``UserError`` propagates.
    ``reset`` clears faults (waiting until the arm is ready), opens the gripper, backs off and moves to the
    scene's sensing pose (``study.worlds.kinova_motion``). Every tick reads the arm's state: a fault, the
    emergency stop, another session taking control, a lost link or a lost camera stops the arm and raises
    ``WorldInterrupted`` (the trial loop keeps the attempt as interrupted). The experimenter confirms a
    success with ``s`` and marks a failure with ``f`` (``task_keys``, polled by ``status`` during attempts), or
    the caller calls ``confirm_success`` / ``mark_failure``. ``last_release_time`` is the world time (s) of the
    last gripper opening after a close, the authors' end-of-task time. ``ground_truth()`` is the base class's
    None: the robot knows the objects only through its camera.

    clock / sleep: the wall clock and its sleep (injectable for tests). fk: ``q (7,) -> base_T_flange`` for
    ``camera_pose_source="fk"`` (default: ``study.worlds.gen3.gen3_forward_kinematics``).
    """

    def __init__(
        self,
        connection: KinovaConnection,
        config: KinovaConfig | None = None,
        camera: RealSenseConfig | RealSenseCamera | None = None,
        *,
        clock: Clock = time.monotonic,
        sleep: Sleep = time.sleep,
        task_keys: TaskKeys | Callable[[], TaskKeys] | None = None,
        fk: Callable[[np.ndarray], np.ndarray] | None = None,
        api: SimpleNamespace | None = None,
    ) -> None:
        self.config = config or KinovaConfig()
        self.control_rate_hz = float(self.config.control_rate_hz)
        self._clock, self._sleep = clock, sleep
        self._task_keys_source = task_keys
        self._task_keys: TaskKeys | None = None
        self._fk = fk
        if self.config.camera_pose_source == "fk" and fk is None:
            from study.worlds.gen3 import gen3_forward_kinematics

            self._fk = gen3_forward_kinematics
        self._closed = False
        self._move: SensingPoseMove | None = None
        self._scene: Scene | None = None
        # The feedback of the last ticks, stamped on the world's clock: the camera pose at a frame's capture time.
        self._history: deque[ArmFeedback] = deque(maxlen=16)
        self._gripper_closed = False
        self._t0 = clock()
        self._next_tick = self._t0
        self._state = TaskStatus(TaskState.RUNNING)
        self._feedback: ArmFeedback | None = None
        self._reference_rotation: np.ndarray | None = None
        self.last_release_time: float | None = None
        self.success_time: float | None = None
        self.overruns = 0
        self.events: list[tuple[float, str]] = []
        self.arm = KinovaArm(connection, api=api)
        self.camera: RealSenseCamera | None = None
        self.watchdog = Watchdog(self.config.watchdog_timeout_s, self._on_stall, clock=clock)
        try:
            self.arm.connect()
            self._flange_T_tool = self.arm.flange_T_tool()
            self._tool_T_flange = invert_transform(self._flange_T_tool)
            self.info = self.arm.device_info()
            n_joints = len(self.arm.feedback().joint_positions)
            if n_joints != 7:
                raise UserError(f"the arm at {connection.ip} reports {n_joints} actuators; this world drives the "
                                f"7-DoF Gen3 (its kinematics and the camera pose assume it)")
            if camera is not None:
                self.camera = camera if isinstance(camera, RealSenseCamera) else RealSenseCamera(camera, clock=clock)
                self.camera.open()
                self.info.update({f"camera_{k}": v for k, v in self.camera.info.items()})
        except BaseException:
            self.arm.close()
            raise
        self.watchdog.start()
        atexit.register(self.close)

    # -- helpers ----------------------------------------------------------------------------------------
    def _now(self) -> float:
        return self._clock() - self._t0

    def _note(self, text: str) -> None:
        self.events.append((self._now(), text))
        log.info("kinova: %s", text)

    def _on_stall(self, stalled_s: float) -> None:
        self.arm.stop_motion()
        self._note(f"watchdog: no control tick for {stalled_s:.2f} s (limit {self.watchdog.timeout_s:g} s); "
                   f"arm stopped")

    def _observe(self, frame: RGBDFrame | None = None) -> Observation:
        fb = self._feedback
        assert fb is not None
        quat = Rotation.from_matrix(fb.base_T_tool[:3, :3]).as_quat()  # x, y, z, w
        return Observation(
            time=self._now(), ee_position=fb.base_T_tool[:3, 3].copy(), ee_orientation=quat,
            gripper_closed=self._gripper_closed, homing=self._move is not None, frame=frame,
            joint_positions=fb.joint_positions.copy(),
        )

    def base_T_flange(self, fb: ArmFeedback | None = None) -> np.ndarray:
        """The flange pose (4x4, base frame) from the configured source, for the latest feedback by default."""
        fb = fb or self._feedback
        assert fb is not None
        if self.config.camera_pose_source == "fk":
            assert self._fk is not None
            return np.asarray(self._fk(fb.joint_positions))
        return fb.base_T_tool @ self._tool_T_flange

    def flange_at(self, t: float) -> np.ndarray:
        """The flange pose (4x4, base frame) at time ``t`` (seconds on the world's clock, not since reset),
        interpolated between the feedback samples of the last ticks: the joint angles (``"fk"``) or the tool pose
        (``"feedback"``: position linearly, orientation by slerp) at a frame's capture time, not at the tick's end.
        Outside the samples kept, the nearest one."""
        samples = list(self._history)
        if not samples:
            return self.base_T_flange()
        before = [f for f in samples if f.time <= t]
        after = [f for f in samples if f.time >= t]
        a = before[-1] if before else samples[0]
        b = after[0] if after else samples[-1]
        w = 0.0 if b.time - a.time <= 1e-9 else (t - a.time) / (b.time - a.time)
        if self.config.camera_pose_source == "fk":
            assert self._fk is not None
            step = (b.joint_positions - a.joint_positions + np.pi) % (2 * np.pi) - np.pi
            return np.asarray(self._fk(a.joint_positions + w * step))
        rotation = Slerp([0.0, 1.0], Rotation.from_matrix([a.base_T_tool[:3, :3], b.base_T_tool[:3, :3]]))([w])
        tool = np.eye(4)
        tool[:3, :3] = rotation.as_matrix()[0]
        tool[:3, 3] = (1.0 - w) * a.base_T_tool[:3, 3] + w * b.base_T_tool[:3, 3]
        return tool @ self._tool_T_flange

    def _frame(self) -> RGBDFrame | None:
        if self.camera is None:
            return None
        try:
            capture = self.camera.latest()
        except WorldInterrupted as exc:
            raise self._interrupt(exc) from exc
        base_T_camera = self.flange_at(capture.capture_time_s) @ np.asarray(self.config.flange_T_camera)
        return RGBDFrame(rgb=capture.rgb, depth=capture.depth, intrinsics=capture.intrinsics,
                         base_T_camera=base_T_camera, time=capture.capture_time_s - self._t0)

    def _angular_hold(self) -> np.ndarray:
        gain = self.config.orientation_gain_per_s
        if gain <= 0 or self._reference_rotation is None or self._feedback is None:
            return np.zeros(3)
        error = Rotation.from_matrix(self._reference_rotation @ self._feedback.base_T_tool[:3, :3].T).as_rotvec()
        w = np.degrees(gain * error)
        n = float(np.linalg.norm(w))
        return w if n <= self.config.max_angular_deg_s else w * (self.config.max_angular_deg_s / n)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("KinovaWorld used after close()")

    # -- interruptions ----------------------------------------------------------------------------------
    def _interrupt(self, exc: WorldInterrupted) -> WorldInterrupted:
        """Stop the arm and note why, before ``exc`` ends the attempt."""
        self.stop()
        self._note(f"interrupted: {exc}")
        return exc

    def _command(self, doing: str, call: Callable[[], object]) -> None:
        """One command to the arm; a refusal or a lost link interrupts the attempt (``doing`` names it)."""
        try:
            call()
        except kortex_errors(self.arm) as exc:
            raise self._interrupt(interruption(self.arm, exc, doing)) from exc

    def _read(self) -> ArmFeedback:
        """The arm's cyclic feedback, stamped on the world's clock and kept for the camera pose. A fault, the
        emergency stop or a lost link interrupts the attempt: the arm may ignore twists while faulted, and
        the attempt must not run on to its time limit as the participant's failure."""
        try:
            fb = replace(self.arm.feedback(), time=self._clock())
        except kortex_errors(self.arm) as exc:
            raise self._interrupt(interruption(self.arm, exc, "reading the arm's feedback")) from exc
        self._feedback = fb
        self._history.append(fb)
        if fb.in_fault:
            raise self._interrupt(WorldInterrupted(fault_line(fb)))
        return fb

    # -- the sensing pose -------------------------------------------------------------------------------
    def _sensing_move(self) -> SensingPoseMove:
        action = self.config.home_action
        target = None
        if not action:
            joints = AUTHORS_SENSING_JOINTS_DEG if self._scene is None else np.degrees(self._scene.sensing_joints)
            target = np.asarray(joints, dtype=float)
        return SensingPoseMove(self.arm, self.config, target, action or "", self._now(), self._note)

    def _advance_move(self, fb: ArmFeedback) -> None:
        move = self._move
        assert move is not None
        try:
            done = move.tick(self._now(), fb)
        except kortex_errors(self.arm) as exc:
            raise self._interrupt(interruption(self.arm, exc, move.phase.value)) from exc
        except WorldInterrupted as exc:
            raise self._interrupt(exc) from exc
        if move.commands_twists:
            self.watchdog.kick()
        else:
            self.watchdog.disarm()
        if done:
            self._move = None
            self._note(f"at {move.name}")

    def go_to_sensing_pose(self, scene: Scene | None = None) -> ArmFeedback:
        """Back off, wait for the arm to be still, move to ``scene``'s sensing pose (the authors' angles when
        None, or the saved ``home_action``), tick by tick on the wall clock; the feedback there."""
        self._check_open()
        self._scene = scene
        self._next_tick = self._clock()
        self._move = self._sensing_move()
        fb = self._read()
        while self._moving():
            self._advance_move(fb)
            if self._moving():
                self._wait_tick()
                fb = self._read()
        return fb

    def _moving(self) -> bool:
        return self._move is not None

    def _get_ready(self) -> None:
        """Clear a fault (waiting until the arm reports ready), single-level servoing, gripper open."""
        try:
            if self.arm.arm_state() == "ARMSTATE_IN_FAULT":
                if not self.config.clear_faults_on_reset:
                    raise WorldInterrupted(fault_line(self.arm.feedback()))
                if not self.arm.clear_faults(self.config.clear_faults_timeout_s, self._clock, self._sleep):
                    waited = self.config.clear_faults_timeout_s
                    raise WorldInterrupted(f"the arm's fault did not clear within {waited:g} s: "
                                           f"{fault_line(self.arm.feedback())}")
                self._note("fault cleared before the attempt")
        except kortex_errors(self.arm) as exc:
            raise self._interrupt(interruption(self.arm, exc, "clearing its faults")) from exc
        except WorldInterrupted as exc:
            raise self._interrupt(exc) from exc
        self._command("setting single-level servoing", self.arm.set_single_level_servoing)
        self._command("opening the gripper", lambda: self.arm.send_gripper(self.config.gripper_open))
        self._gripper_closed = False

    # -- World ------------------------------------------------------------------------------------------
    def reset(
        self, scene: Scene | None, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> Observation:
        """Make the arm ready (faults cleared and the arm ready again, single-level servoing), open the gripper,
        back off and move to ``scene``'s ``[sensing_pose]`` (``go_to_sensing_pose``), restart the clock. The
        experimenter lays out ``scene`` by hand: the arm reads only its sensing pose, and None (a bench run with
        no task) moves to the authors' angles. ``seed`` is unused on hardware, and so is ``time_limit_s``: the
        trial loop ends an attempt at its limit (seconds on this world's clock); the arm judges no task.
        Raises ``WorldInterrupted`` (the arm stopped) when the arm cannot get ready or reach the pose."""
        self._check_open()
        self.stop()
        self._history.clear()
        self._get_ready()
        self.go_to_sensing_pose(scene)
        self._state = TaskStatus(TaskState.RUNNING)
        self.last_release_time = None
        self.success_time = None
        self._t0 = self._clock()
        self._next_tick = self._t0
        fb = self._read()
        self._reference_rotation = fb.base_T_tool[:3, :3].copy()
        if self._task_keys_source is not None:
            src = self._task_keys_source
            # An instance is shared across attempts; a class or factory gives a fresh one per attempt (a terminal
            # is in single-key mode only while an attempt runs, so the questionnaire can read lines in between).
            is_instance = hasattr(src, "poll") and not isinstance(src, type)
            self._task_keys = src if is_instance else src()  # type: ignore[operator,assignment]
        return self._observe()

    def step(self, command: WorldCommand, want_frame: bool = False) -> Observation:
        """Send one tick's command, wait for the next tick of the wall clock, observe (see the module doc)."""
        self._check_open()
        velocity = np.asarray(command.velocity, dtype=float).reshape(3)
        if not np.all(np.isfinite(velocity)):
            self.stop()
            raise ValueError(f"non-finite velocity command {velocity}")
        # A command issued while the last observation said "homing" keeps its velocity ignored (the contract),
        # even when the move ended meanwhile.
        was_homing = self._move is not None
        if command.gripper is GripperAction.CLOSE:
            self._command("closing the gripper", lambda: self.arm.send_gripper(self.config.gripper_closed))
            self._gripper_closed = True
        elif command.gripper is GripperAction.OPEN:
            self._command("opening the gripper", lambda: self.arm.send_gripper(self.config.gripper_open))
            if self._gripper_closed:
                self.last_release_time = self._now()
            self._gripper_closed = False
        if command.go_home and self._move is None:
            self.arm.stop_motion()
            self.watchdog.disarm()
            self._move = self._sensing_move()
        if self._move is None and not was_homing:
            speed = float(np.linalg.norm(velocity))
            if speed > self.config.speed_m_s:
                velocity = velocity * (self.config.speed_m_s / speed)
            angular = self._angular_hold()
            self._command("sending a twist", lambda: self.arm.send_twist(velocity, angular))
            if speed > 0 or np.any(angular):
                self.watchdog.kick()
            else:
                self.watchdog.disarm()
        self._wait_tick()
        fb = self._read()
        if self._move is not None:
            self._advance_move(fb)
        return self._observe(self._frame() if want_frame else None)

    def _wait_tick(self) -> None:
        period = 1.0 / self.control_rate_hz
        self._next_tick += period
        now = self._clock()
        if self._next_tick > now:
            self._sleep(self._next_tick - now)
        else:
            # Behind schedule: count it and start a fresh schedule rather than bursting ticks to catch up.
            self.overruns += 1
            self._next_tick = now

    def status(self) -> TaskStatus:
        """Running until the experimenter confirms success (``s``) or marks a failure (``f``)."""
        if self._state.state is TaskState.RUNNING and self._task_keys is not None:
            key = self._task_keys.poll()
            if key in ("s", "S"):
                self.confirm_success()
            elif key in ("f", "F"):
                self.mark_failure("experimenter marked failure")
        return self._state

    def confirm_success(self) -> None:
        """The experimenter saw the task done: success at the current world time."""
        if self._state.state is TaskState.RUNNING:
            self.success_time = self._now()
            reason = f"confirmed by the experimenter at {self.success_time:.2f} s"
            if self.last_release_time is not None:
                reason += f"; last gripper release at {self.last_release_time:.2f} s"
            self._state = TaskStatus(TaskState.SUCCESS, reason)

    def mark_failure(self, reason: str = "experimenter marked failure") -> None:
        if self._state.state is TaskState.RUNNING:
            self._state = TaskStatus(TaskState.FAILURE, reason)

    def stop(self) -> None:
        """Zero twist and ``Stop`` now (also aborts a move to the sensing pose). Idempotent; never raises."""
        self.watchdog.disarm()
        self._move = None
        if self.arm.connected:
            self.arm.stop_motion()
        keys, self._task_keys = self._task_keys, None
        close = getattr(keys, "close", None)
        if callable(close) and keys is not self._task_keys_source:
            close()

    def close(self) -> None:
        """Stop the arm, then release the watchdog, the camera and the Kortex session. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self.stop()
        finally:
            self.watchdog.close()
            try:
                if self.camera is not None:
                    self.camera.close()
            finally:
                self.arm.close()
                atexit.unregister(self.close)

    # -- check ------------------------------------------------------------------------------------------
    def jog(self, axis: int = 2, distance_m: float = 0.02, speed_m_s: float = 0.01) -> float:
        """Move ``distance_m`` along base axis ``axis`` (0 x, 1 y, 2 z) and back at ``speed_m_s``, through ``step``.

        Returns the largest displacement measured from cyclic feedback (metres), for ``check --move``.
        """
        self._check_open()
        # Twists are taken in single-level servoing only; the arm may have been left in another mode.
        self.arm.set_single_level_servoing()
        self._feedback = self.arm.feedback()
        start = self._feedback.base_T_tool[:3, 3].copy()
        self._reference_rotation = self._feedback.base_T_tool[:3, :3].copy()
        self._next_tick = self._clock()
        ticks = max(1, round(distance_m / speed_m_s * self.control_rate_hz))
        peak = 0.0
        try:
            for sign in (1.0, -1.0):
                v = np.zeros(3)
                v[axis] = sign * min(speed_m_s, self.config.speed_m_s)
                for _ in range(ticks):
                    obs = self.step(WorldCommand(velocity=v))
                    peak = max(peak, float(np.linalg.norm(obs.ee_position - start)))
        finally:
            self.stop()
        return peak


ENV_SETTINGS = {
    "hand_eye": "VOSA_HAND_EYE",
    "camera_serial": "VOSA_CAMERA_SERIAL",
    "home_action": "VOSA_KINOVA_HOME_ACTION",
    "camera_pose_source": "VOSA_CAMERA_POSE_SOURCE",
}


def make_kinova_world(protocol_or_params: Protocol | KinovaConfig, args: Mapping[str, Any] | object | None = None,
                      **inject: Any
                      ) -> KinovaWorld:
    """The Kinova world for ``vosa-study run --world kinova``: connection from ``args`` or the environment.

    protocol_or_params: a ``study.protocol.Protocol`` (its control_rate_hz, speed_m_s and camera width/height
    are used), or a ``KinovaConfig``. args: a mapping or namespace with any of kinova_ip, kinova_username,
    kinova_password, camera ("realsense" | "none", default "realsense"), camera_serial, camera_fps,
    spatial_filter, hole_filling, hand_eye (a 4x4 array), camera_pose_source, watchdog_s, home_action (a saved
    joint-angle action to run instead of the move to the scene's sensing-pose angles), experimenter_keys
    (default True: ``s`` / ``f`` on the terminal during attempts; pass False when the caller routes keys to
    ``confirm_success`` / ``mark_failure`` itself). hand_eye, camera_serial, home_action and
    camera_pose_source fall back to the environment (``ENV_SETTINGS``: VOSA_HAND_EYE as "x y z rx ry rz" in
    metres and degrees or 16 numbers, VOSA_CAMERA_SERIAL, VOSA_KINOVA_HOME_ACTION, VOSA_CAMERA_POSE_SOURCE), so
    a lab sets them once per machine. inject: passed to ``KinovaWorld`` (clock, sleep, task_keys, fk, api).
    """
    given = dict(args) if isinstance(args, Mapping) else dict(vars(args)) if args is not None else {}
    for name, var in ENV_SETTINGS.items():
        if given.get(name) is None and os.environ.get(var):
            value: Any = os.environ[var]
            given[name] = parse_transform(value, var) if name == "hand_eye" else value
    connection = KinovaConnection.from_options(given.get("kinova_ip"), given.get("kinova_username"),
                                               given.get("kinova_password"))
    if isinstance(protocol_or_params, KinovaConfig):
        config = protocol_or_params
        width, height = 640, 480
    else:
        p = protocol_or_params
        width, height = p.camera.width, p.camera.height
        config = KinovaConfig(control_rate_hz=p.control_rate_hz, speed_m_s=p.speed_m_s)
    overrides: dict[str, Any] = {}
    for arg, name, cast in (("watchdog_s", "watchdog_timeout_s", float), ("home_action", "home_action", str),
                            ("camera_pose_source", "camera_pose_source", str)):
        if given.get(arg) is not None:
            overrides[name] = cast(given[arg])
    if given.get("hand_eye") is not None:
        overrides["flange_T_camera"] = np.asarray(given.get("hand_eye"), dtype=float)
    if overrides:
        config = replace(config, **overrides)
    camera: RealSenseConfig | None = None
    if str(given.get("camera", "realsense")) != "none":
        camera = RealSenseConfig(width=width, height=height, fps=int(given.get("camera_fps", 30)),
                                 serial=given.get("camera_serial"),
                                 spatial_filter=bool(given.get("spatial_filter", False)),
                                 hole_filling=bool(given.get("hole_filling", False)))
    if "task_keys" not in inject and given.get("experimenter_keys", True):
        inject["task_keys"] = TerminalTaskKeys
    return KinovaWorld(connection, config, camera, **inject)
