"""The PyBullet simulation of the study (SPEC 2.1): our Gen3 model, a wrist RGB-D camera and the task scene.

``PyBulletWorld`` implements ``study.worlds.base.World``. Each world owns its own physics client (several
worlds in one process do not interfere). Physics runs at 240 Hz in fixed steps; ``step`` advances one
control period (``round(240 / control_rate_hz)`` physics steps: 0.1 s at 10 Hz, 1/30 s at 30 Hz).

Arm control is resolved-rate: each control tick computes the TCP's 6x7 Jacobian once (pybullet's
``calculateJacobian``) and solves damped least squares for joint velocities that give the commanded
linear velocity while an orientation error term holds the tool pointing down; a null-space term pulls the
arm toward its sensing posture, joints about to pass a limit are locked for the tick, and joint and
Cartesian speeds are capped. The joints run under pybullet's velocity motors, which sag under load; feedback
(proportional and a bounded integral) on a reference that moves with the command makes the TCP, a held
object included, move at the commanded speed. Where the tool-down arm cannot go on (joint 6 at its limit at
the top of the workspace) it stops and holds instead of drifting.

``reset`` empties the physics server and restarts every piece of the controller's and gripper's state, so
one world can serve a whole session: an attempt runs bit for bit as it would in a new world.

Frames: base (x forward, y left, z up, origin at the base of joint 1); the TCP between the finger pads;
the wrist camera in OpenCV axes (x right, y down, z forward), so ``vosa.perception.perceive`` runs on
its frames unchanged.
"""

from __future__ import annotations

import itertools
import math
import os
import shutil
import sys
import tempfile
import time as wallclock
import weakref
from dataclasses import dataclass, field

import numpy as np

from study.errors import UserError
from study.scenes import Fixture, Scene, SceneObject
from study.worlds import gen3
from study.worlds.base import GripperCommand, Observation, TaskState, TaskStatus, World, WorldCommand
from study.worlds.sim_render import (
    RenderResult,
    connect,
    disconnect,
    load_egl_plugin,
    look_at,
    p,
    render,
    sensor_depth,
)
from vosa.camera import CameraIntrinsics, RGBDFrame

PHYSICS_HZ = 240.0
TIP_LIMIT_DEG = 45.0
DEFAULT_TIME_LIMIT_S = 300.0
# Control gains (1/s): position feedback on the integrated reference, orientation feedback, posture.
POSITION_GAIN = 3.0
# Integral action (1/s^2) removes the steady offset the few solver iterations leave under gravity (the joint
# motors sag by a few hundredths of a rad/s); its state is capped so a blocked arm does not wind it up.
INTEGRAL_GAIN = 4.0
INTEGRAL_LIMIT = 0.006  # m s
INTEGRAL_BAND = 0.005  # m: the integral only acts on errors smaller than this
# The position feedback may exceed the speed cap by this fraction: with none, a command at the cap (the
# study's 5 cm/s) saturates, the integral freezes at a stale value and a held payload rises 20 % slow.
FEEDBACK_HEADROOM = 0.3
# With joints locked at a limit, a linear velocity missed by more than this fraction: the arm cannot follow.
BLOCKED_TOLERANCE = 0.25
ORIENTATION_GAIN = 3.0
POSTURE_GAIN = 0.5
DLS_DAMPING = 0.03
JOINT_LIMIT_MARGIN = 0.03  # rad
JOINT_FORCE = 200.0  # N m: velocity motors strong enough to push objects and hold against gravity
FINGER_FORCE = 40.0  # N
PLACED_TOLERANCE_M = 0.015
# Grasp: the object's extent along the closing axis may pass the pads' inner faces by this much (m), and
# the pads must reach this far (m) down its side.
GRASP_TOLERANCE_M = 0.002
GRASP_MIN_OVERLAP_M = 0.005
PLACED_TILT_DEG = 20.0
QUIET_FIRST_RENDERS = 4  # renders silenced at first (the EGL renderer prints "ven = ..." on the first two)


@dataclass(frozen=True, eq=False)
class ObjectState:
    """Privileged state of one object: position (3,) m (centre), orientation (4,) xyzw, tilt from upright
    in degrees, present (on the table; False until the roommate brings it), held by the gripper."""

    name: str
    kind: str
    position: np.ndarray
    orientation: np.ndarray
    tilt_deg: float
    present: bool
    held: bool


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The simulator's truth (tests, the oracle counter, the simulated operator): objects by name."""

    time: float
    objects: dict[str, ObjectState]
    held: str | None

    def positions(self, present_only: bool = True) -> dict[str, np.ndarray]:
        return {n: s.position for n, s in self.objects.items() if s.present or not present_only}


@dataclass
class _Body:
    spec: SceneObject
    uid: int = -1
    start_position: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _quat_matrix(q: tuple[float, ...] | np.ndarray) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(list(q))).reshape(3, 3)


def _release(client: int, tmpdir: str) -> None:
    """Disconnect a world's physics client (quietly) and remove its temporary files."""
    disconnect(client)
    shutil.rmtree(tmpdir, True)


def _tilt_deg(q: tuple[float, ...]) -> float:
    r = _quat_matrix(q)
    return math.degrees(math.acos(max(-1.0, min(1.0, r[2, 2]))))


class PyBulletWorld(World):
    """The simulated Gen3 with its wrist camera on the task table.

    control_rate_hz: control ticks per second (10 the authors'; 30 works). speed_limit_m_s: cap on the
    commanded TCP speed (the policies already scale to 0.05 m/s; this is a safety cap); the feedback that
    makes up for the motors' sag may add ``FEEDBACK_HEADROOM`` (30 %) of it while the arm lags.
    camera_width / camera_height: wrist-camera pixels (D435i colour intrinsics scaled, same field of view).
    gui: open PyBullet's window (needs a display). seed: default seed for the depth noise.
    video_path: optional MP4 of the attempt (overview and wrist views side by side). time_limit_s: the
    attempt's limit when ``reset`` is not given one (the protocol owns it; else the scene's).
    renderer: "auto" (EGL plugin, else TinyRenderer), "egl" or "tiny". depth_noise: D435i-like noise.
    """

    def __init__(
        self,
        control_rate_hz: float = 10.0,
        speed_limit_m_s: float = 0.1,
        camera_width: int = 320,
        camera_height: int = 240,
        gui: bool = False,
        seed: int = 0,
        video_path: str | None = None,
        time_limit_s: float | None = None,
        renderer: str = "auto",
        depth_noise: bool = True,
        home_speed_m_s: float = 0.1,
        video_fps: float = 5.0,
        solver_iterations: int = 10,
        realtime: bool = False,
    ) -> None:
        if control_rate_hz <= 0 or control_rate_hz > PHYSICS_HZ:
            raise ValueError(f"control_rate_hz must be in (0, {PHYSICS_HZ}], got {control_rate_hz}")
        if renderer not in ("auto", "egl", "tiny"):
            raise ValueError(f"renderer must be auto, egl or tiny, got {renderer!r}")
        self.control_rate_hz = float(control_rate_hz)
        self.substeps = max(1, round(PHYSICS_HZ / control_rate_hz))
        self.dt = self.substeps / PHYSICS_HZ
        self.speed_limit_m_s = float(speed_limit_m_s)
        self.home_speed_m_s = float(home_speed_m_s)
        self.intrinsics = CameraIntrinsics.d435i_color(camera_width, camera_height)
        self.seed = seed
        self.depth_noise = depth_noise
        self.default_time_limit_s = time_limit_s
        self.solver_iterations = solver_iterations
        # A person at the joystick needs the arm to move in real time; scripted and simulated operators don't.
        self.realtime = realtime
        self._wall_origin: float | None = None
        self.gui = gui
        if gui:
            has_display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            if sys.platform.startswith("linux") and not has_display:
                raise UserError("--gui: no display here (DISPLAY is not set); run headless without --gui")
            self.client = connect(p.GUI)
        else:
            self.client = connect(p.DIRECT)
        if self.client < 0:
            raise UserError("could not start the PyBullet physics server" + (" with a window" if gui else ""))
        self._closed = False
        self._tmpdir = tempfile.mkdtemp(prefix="vosa_world_")
        # Also at interpreter exit for a world never closed: its disconnect prints too, silenced there.
        self._finalizer = weakref.finalize(self, _release, self.client, self._tmpdir)
        self._urdf = gen3.write_gen3_urdf(self._tmpdir)
        self.renderer_name = "opengl" if gui else "tiny"
        self._renderer = p.ER_BULLET_HARDWARE_OPENGL if gui else p.ER_TINY_RENDERER
        if not gui and renderer in ("auto", "egl") and load_egl_plugin(self.client) >= 0:
            self.renderer_name, self._renderer = "egl", p.ER_BULLET_HARDWARE_OPENGL
        elif renderer == "egl" and not gui:
            raise UserError("the EGL renderer plugin did not load here; use renderer 'auto' or 'tiny'")
        self._video_path = video_path
        self._video_fps = video_fps
        self._writer = None
        self._ik_cache: dict[tuple[float, ...], np.ndarray] = {}
        self._renders = 0
        self._render_sizes: set[tuple[int, int]] = set()
        self.scene: Scene | None = None
        self.robot = -1
        self.time = 0.0
        self._status = TaskStatus(TaskState.RUNNING)
        self.events: list[tuple[float, str]] = []

    # ------------------------------------------------------------------ setup

    def _setup_physics(self) -> None:
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=c)
        p.setPhysicsEngineParameter(
            numSolverIterations=self.solver_iterations,
            deterministicOverlappingPairs=1,
            numSubSteps=0,
            physicsClientId=c,
        )
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)

    def _load_robot(self, q: np.ndarray) -> None:
        c = self.client
        self.robot = p.loadURDF(
            self._urdf, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
        index = {}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            index[info[1].decode()] = i
            index["link:" + info[12].decode()] = i
        self._arm = [index[j.name] for j in gen3.GEN3_JOINTS]
        self._fingers = [index["left_finger_joint"], index["right_finger_joint"]]
        self._ee_link = index["link:end_effector_link"]
        self._tcp_link = index["link:tcp_link"]
        self._cam_link = index["link:camera_link"]
        self._gripper_links = [self._ee_link, *self._fingers]
        # Movable DoFs in pybullet's order (arm + fingers), for calculateJacobian's argument lists.
        self._movable = [
            i
            for i in range(p.getNumJoints(self.robot, physicsClientId=c))
            if p.getJointInfo(self.robot, i, physicsClientId=c)[2] != p.JOINT_FIXED
        ]
        self._arm_cols = [self._movable.index(j) for j in self._arm]
        for j, a in zip(self._arm, q, strict=True):
            p.resetJointState(self.robot, j, float(a), physicsClientId=c)
        for j in self._fingers:
            p.resetJointState(self.robot, j, gen3.GRIPPER_MAX_HALF_OPENING, physicsClientId=c)
        for link in range(-1, p.getNumJoints(self.robot, physicsClientId=c)):
            p.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        for link in self._fingers:
            p.changeDynamics(self.robot, link, lateralFriction=1.0, physicsClientId=c)

    def _static_box(self, size: np.ndarray, centre: np.ndarray, colour: np.ndarray) -> int:
        c = self.client
        half = (np.asarray(size) / 2.0).tolist()
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[*colour.tolist(), 1.0], physicsClientId=c)
        return p.createMultiBody(0.0, col, vis, basePosition=np.asarray(centre).tolist(), physicsClientId=c)

    def _build_fixture(self, f: Fixture, table_h: float) -> int:
        size = f.size
        return self._static_box(size, np.array([f.position[0], f.position[1], table_h + size[2] / 2.0]), f.colour)

    def _spawn(self, body: _Body, xy: np.ndarray, table_h: float) -> None:
        c = self.client
        o = body.spec
        sx, sy, sz = o.size.tolist()
        if o.kind == "box":
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], physicsClientId=c)
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], rgbaColor=[*o.colour.tolist(), 1], physicsClientId=c
            )
        else:
            col = p.createCollisionShape(p.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=c)
            vis = p.createVisualShape(
                p.GEOM_CYLINDER, radius=sx / 2, length=sz, rgbaColor=[*o.colour.tolist(), 1], physicsClientId=c
            )
        pos = [float(xy[0]), float(xy[1]), table_h + sz / 2.0 + 1e-4]
        orn = p.getQuaternionFromEuler([0.0, 0.0, o.yaw])
        body.uid = p.createMultiBody(o.mass, col, vis, basePosition=pos, baseOrientation=orn, physicsClientId=c)
        p.changeDynamics(
            body.uid,
            -1,
            lateralFriction=o.friction,
            rollingFriction=0.0005,
            spinningFriction=0.001,
            physicsClientId=c,
        )
        body.start_position = np.array(pos)
        self._uid_to_name[body.uid] = o.name

    def sensing_joint_positions(self, scene: Scene) -> np.ndarray:
        """(7,) rad: the arm posture putting the TCP at the scene's sensing pose, tool pointing down."""
        key = tuple(np.round(scene.sensing_pose, 6).tolist())
        if key not in self._ik_cache:
            seed = np.array([0.0, 0.5, math.pi, -2.0, 0.0, -0.6, math.pi / 2])
            try:
                self._ik_cache[key] = gen3.gen3_inverse_kinematics(scene.sensing_pose, q0=seed)
            except ValueError as exc:
                raise UserError(f"{scene.source or scene.name}: sensing_pose.position: {exc}") from None
        # A copy: a caller changing the array must not move every later attempt's sensing posture.
        return self._ik_cache[key].copy()

    def reset(
        self,
        scene: object,
        seed: int | None = None,
        time_limit_s: float | None = None,
        video_path: str | None = None,
    ) -> Observation:
        """Lay out ``scene`` (a ``study.scenes.Scene``), put the arm at its sensing pose, restart the clock.

        seed: the depth-noise seed (default: the constructor's). time_limit_s: this attempt's limit
        (default: the constructor's, else the scene's ``time_limit_s``). video_path: record this attempt to
        that MP4 (default: the constructor's ``video_path``, rewritten on every reset; None there: no video).
        """
        if not isinstance(scene, Scene):
            raise TypeError(f"expected a study.scenes.Scene, got {type(scene).__name__}")
        self._check_open()
        q_home = self.sensing_joint_positions(scene)  # an unreachable pose fails before anything changes
        # One session keeps one world for every attempt: nothing of the last attempt may reach this one.
        # The physics server is emptied (bodies, constraints, motors, collision filters, solver state) and
        # every piece of the controller's and the gripper's state starts over, as in a new world.
        self._clear_attempt_state()
        self.scene = scene
        self._setup_physics()
        self._load_robot(q_home)
        self._q_rest = q_home.copy()
        th = scene.table.height
        table_size = np.array([scene.table.size[0], scene.table.size[1], 0.04])
        self._table = self._static_box(
            table_size, np.array([scene.table.centre[0], scene.table.centre[1], th - 0.02]), scene.table.colour
        )
        self._fixtures = {f.name: self._build_fixture(f, th) for f in scene.fixtures}
        for o in scene.objects:
            body = _Body(o)
            self._bodies[o.name] = body
            if o.present:
                self._spawn(body, o.position, th)
        self._rng = np.random.default_rng(self.seed if seed is None else seed)
        self._time_limit = (
            time_limit_s
            if time_limit_s is not None
            else (self.default_time_limit_s if self.default_time_limit_s is not None else scene.time_limit_s)
        )
        self._apply_fingers()
        self._set_joint_velocities(np.zeros(7))
        # Let the objects settle on the table before the clock starts.
        for _ in range(12):
            p.stepSimulation(physicsClientId=self.client)
        for body in self._bodies.values():
            if body.uid >= 0:
                pos = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)[0]
                body.start_position = np.array(pos)
        self._x_ref = self._tcp_pose()[0]
        path = video_path if video_path is not None else self._video_path
        if path is not None:
            self._open_video(path)
        return self._observe(want_frame=False)

    def _clear_attempt_state(self) -> None:
        """Put every per-attempt attribute back to its value in a new world (the physics is reset apart)."""
        self.time = 0.0
        self._wall_origin = None
        self._status = TaskStatus(TaskState.RUNNING)
        self.events = []
        self._events_done = 0
        self._uid_to_name: dict[int, str] = {}
        self._bodies: dict[str, _Body] = {}
        # Gripper: open, holding nothing, no constraint, no collisions waiting to come back.
        self._gripper_closed = False
        self._held: str | None = None
        self._constraint = -1
        self._reenable: str | None = None
        self._finger_target = gen3.GRIPPER_MAX_HALF_OPENING
        # Controller: no homing, tool-down target, no integral action; the reference is set once the arm is in.
        self._homing: list[np.ndarray] = []
        self._homing_started = 0.0
        self._rot_des = gen3.TOOL_DOWN_ROTATION.copy()
        self._integral = np.zeros(3)
        self._x_ref = np.zeros(3)
        self._last_frame: RGBDFrame | None = None
        self._next_video = 0.0
        if self._writer is not None:  # the previous attempt's video is complete
            self._writer.release()
            self._writer = None

    # ------------------------------------------------------------------ state

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this PyBulletWorld is closed")

    def _joint_positions(self) -> np.ndarray:
        states = p.getJointStates(self.robot, self._arm, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def _tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        ls = p.getLinkState(self.robot, self._tcp_link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(ls[5])

    def camera_pose(self) -> np.ndarray:
        """base_T_camera (4x4): the wrist camera's optical frame (OpenCV axes) now."""
        ls = p.getLinkState(self.robot, self._cam_link, computeForwardKinematics=True, physicsClientId=self.client)
        t = np.eye(4)
        t[:3, :3] = _quat_matrix(ls[5])
        t[:3, 3] = ls[4]
        return t

    def _finger_opening(self) -> float:
        states = p.getJointStates(self.robot, self._fingers, physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    # ------------------------------------------------------------------ control

    def _set_joint_velocities(self, qdot: np.ndarray) -> None:
        p.setJointMotorControlArray(
            self.robot,
            self._arm,
            p.VELOCITY_CONTROL,
            targetVelocities=qdot.tolist(),
            forces=[JOINT_FORCE] * 7,
            physicsClientId=self.client,
        )

    def _apply_fingers(self) -> None:
        p.setJointMotorControlArray(
            self.robot,
            self._fingers,
            p.POSITION_CONTROL,
            targetPositions=[self._finger_target] * 2,
            forces=[FINGER_FORCE] * 2,
            positionGains=[0.3] * 2,
            physicsClientId=self.client,
        )

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        """6x7 TCP Jacobian (linear; angular) from pybullet, for the arm joints only."""
        all_q = [s[0] for s in p.getJointStates(self.robot, self._movable, physicsClientId=self.client)]
        zeros = [0.0] * len(all_q)
        # The TCP link's centre of mass coincides with its frame (see gen3._dummy_link), so local offset 0.
        lin, ang = p.calculateJacobian(
            self.robot, self._tcp_link, [0.0, 0.0, 0.0], all_q, zeros, zeros, physicsClientId=self.client
        )
        jac = np.vstack([np.asarray(lin), np.asarray(ang)])
        return jac[:, self._arm_cols]

    def _resolved_rate(self, v: np.ndarray, cap: float) -> np.ndarray:
        """Joint velocities (7,) rad/s for TCP linear velocity ``v`` (3,) m/s, tool held pointing down.

        The feed-forward ``v`` is already within ``cap`` m/s; the feedback on the reference may add up to
        ``FEEDBACK_HEADROOM`` of ``cap`` on top, so that a sagging arm (a held payload) still moves at the
        commanded speed. Where a joint limit blocks the commanded motion (the edge of the tool-down
        workspace) the arm stops along that direction instead of trading the command for a drift.
        """
        q = self._joint_positions()
        x, quat = self._tcp_pose()
        # A blocked arm must not wind up its reference: keep it within 2 cm of where the TCP is.
        lag = self._x_ref - x
        n = np.linalg.norm(lag)
        if n > 0.02:
            self._x_ref = x + lag * (0.02 / n)
        # The error is to the reference now; the feed-forward carries the tick's motion. (Advancing the
        # reference first made the feedback add a third of ``v`` again and the TCP ran ahead of it.)
        error = self._x_ref - x
        self._x_ref = self._x_ref + v * self.dt
        linear = v + POSITION_GAIN * error + INTEGRAL_GAIN * self._integral
        limit = cap * (1.0 + FEEDBACK_HEADROOM)
        speed = float(np.linalg.norm(linear))
        if speed > limit:
            linear *= limit / speed
        elif np.linalg.norm(error) < INTEGRAL_BAND:
            # Anti-windup: integrate only unsaturated and near the reference. The integral is for the small
            # steady sag; a transient lag (a start from rest) wound it up and the TCP then overshot the command.
            self._integral = self._integral + error * self.dt
            n = np.linalg.norm(self._integral)
            if n > INTEGRAL_LIMIT:
                self._integral *= INTEGRAL_LIMIT / n
        twist = np.concatenate(
            [
                linear,
                ORIENTATION_GAIN * gen3.rotation_error(self._rot_des, _quat_matrix(quat)),
            ]
        )
        jac = self._jacobian(q)
        qdot, locked = self._solve(jac, twist, q)
        if locked:
            # With joints locked the other six must give the whole twist; where they cannot (the arm is at
            # its reach with the tool down, joint 6 at its limit, the six left singular) damped least squares
            # answers with motion elsewhere: a held bottle commanded up sank and slid 17 cm sideways. Then the
            # arm stops at the edge: the command's lead is dropped, the rest of the reference is held with all
            # seven joints, and only as far as the limits let that go.
            achieved = jac[:3] @ qdot
            if np.linalg.norm(achieved - linear) > BLOCKED_TOLERANCE * max(float(np.linalg.norm(linear)), 0.01):
                lag = self._x_ref - x
                heading = v / max(float(np.linalg.norm(v)), 1e-12)
                self._x_ref = x + lag - max(0.0, float(lag @ heading)) * heading
                hold = POSITION_GAIN * (self._x_ref - x) + INTEGRAL_GAIN * self._integral
                twist = np.concatenate([hold, twist[3:]])
                free, _ = self._solve(jac, twist, q, lock=False)
                qdot = free * self._limit_fraction(q, free)
        scale = np.max(np.abs(qdot) / gen3.GEN3_MAX_JOINT_SPEED)
        if scale > 1.0:
            qdot /= scale
        return qdot

    def _solve(self, jac: np.ndarray, twist: np.ndarray, q: np.ndarray, lock: bool = True) -> tuple[np.ndarray, bool]:
        """Damped least squares for ``twist`` (6,) plus the posture term: joint velocities (7,) rad/s, and
        whether joints about to pass a limit were locked for the tick (``lock``)."""
        active = np.ones(7, dtype=bool)
        qdot = np.zeros(7)
        for _ in range(2 if lock else 1):
            ja = jac[:, active]
            inv = ja.T @ np.linalg.inv(ja @ ja.T + DLS_DAMPING**2 * np.eye(6))
            qa = inv @ twist
            # Posture in the null space keeps the redundant DoF near the sensing posture, away from limits.
            # The projector comes from the exact pseudo-inverse: the damped one leaks into the task space and
            # would leave a steady offset against the position feedback.
            null = np.eye(ja.shape[1]) - np.linalg.pinv(ja, rcond=1e-3) @ ja
            qa += null @ (POSTURE_GAIN * (self._q_rest - q)[active])
            qdot = np.zeros(7)
            qdot[active] = qa
            nxt = q + qdot * self.dt
            hitting = ((nxt < gen3.GEN3_LOWER + JOINT_LIMIT_MARGIN) & (qdot < 0)) | (
                (nxt > gen3.GEN3_UPPER - JOINT_LIMIT_MARGIN) & (qdot > 0)
            )
            if not hitting.any() or not lock:
                break
            active &= ~hitting
        return qdot, not active.all()

    def _limit_fraction(self, q: np.ndarray, qdot: np.ndarray) -> float:
        """The largest s in [0, 1] for which ``q + s qdot dt`` stays inside the joint limits' margin."""
        s = 1.0
        lower, upper = gen3.GEN3_LOWER + JOINT_LIMIT_MARGIN, gen3.GEN3_UPPER - JOINT_LIMIT_MARGIN
        for i in range(7):
            step = qdot[i] * self.dt
            if step < 0 and np.isfinite(lower[i]):
                s = min(s, max(0.0, (lower[i] - q[i]) / step))
            elif step > 0 and np.isfinite(upper[i]):
                s = min(s, max(0.0, (upper[i] - q[i]) / step))
        return s

    def _homing_velocity(self) -> np.ndarray:
        # The reference (not the lagging TCP) walks the waypoints, so it ends exactly on the sensing pose;
        # homing is over once the TCP has caught up with it there.
        while self._homing:
            goal = self._homing[0]
            d = goal - self._x_ref
            dist = float(np.linalg.norm(d))
            if dist < 1e-6:
                if len(self._homing) > 1:
                    self._homing.pop(0)
                    continue
                if np.linalg.norm(self._tcp_pose()[0] - goal) < 0.002:
                    self._homing.pop(0)
                return np.zeros(3)
            return d / dist * min(self.home_speed_m_s, dist / self.dt)
        return np.zeros(3)

    def _start_homing(self) -> None:
        assert self.scene is not None
        x, _ = self._tcp_pose()
        target = self.scene.sensing_pose
        # Rise first, then go straight across: the fingertips (2 cm below the TCP) clear every object top
        # near the gripper, so the motion does not drag a just-released object along.
        rise_z = max(x[2], target[2])
        for body in self._bodies.values():
            if body.uid >= 0 and self._held != body.spec.name:
                lo, hi = p.getAABB(body.uid, physicsClientId=self.client)
                centre = (np.array(lo) + np.array(hi)) / 2.0
                if np.linalg.norm(centre[:2] - x[:2]) < 0.12:
                    rise_z = max(rise_z, hi[2] + 0.05)
        rise = np.array([x[0], x[1], rise_z])
        self._homing = [rise, target.copy()]
        self._homing_started = self.time
        self._x_ref = x
        self.events.append((self.time, "homing started"))

    # ------------------------------------------------------------------ gripper

    def _pad_positions(self) -> tuple[float, float]:
        """Where the two finger pads' inner faces are now, in m along the TCP's closing (x) axis from the TCP:
        (left, +q_left) and (right, -q_right)."""
        left, right = (s[0] for s in p.getJointStates(self.robot, self._fingers, physicsClientId=self.client))
        return float(left), -float(right)

    def _half_width(self, body: _Body, orn: tuple[float, ...], axis: np.ndarray) -> float:
        """Half the extent (m) of ``body``'s solid, at orientation ``orn``, along the unit ``axis`` (base frame)."""
        r = _quat_matrix(orn)
        size = body.spec.size
        if body.spec.kind == "box":
            return float(np.abs(r.T @ axis) @ (size / 2.0))
        # A cylinder: its radius across its axis, half its height along it.
        cos = abs(float(r[:, 2] @ axis))
        return float(size[0] / 2.0 * math.sqrt(max(0.0, 1.0 - cos * cos)) + size[2] / 2.0 * cos)

    def _object_between_fingers(self) -> str | None:
        """The object whose footprint lies between the finger pads (None: closing would hold nothing).

        Along the closing axis the object's whole extent (centre offset +- its radius or half width) must lie
        between the pads' inner faces, within ``GRASP_TOLERANCE_M``: an object that a finger would land on
        is not between them. Across it, the pads' centre line must cross the object; vertically the pads
        must reach at least ``GRASP_MIN_OVERLAP_M`` down its side. Of several, the one nearest the TCP.
        """
        x, quat = self._tcp_pose()
        r = _quat_matrix(quat)
        closing, across, up = r[:, 0], r[:, 1], -r[:, 2]  # the fingers move along the TCP's x axis
        left, right = self._pad_positions()
        # The pads span from the fingertips (2 cm below the TCP) up the fingers' length.
        tip = gen3.GRIPPER_BODY_SIZE[2] + gen3.GRIPPER_FINGER_LENGTH - gen3.GEN3_TCP_OFFSET
        pad_low, pad_high = -tip, gen3.GRIPPER_FINGER_LENGTH - tip
        best, best_d = None, math.inf
        for name, body in self._bodies.items():
            if body.uid < 0:
                continue
            pos, orn = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)
            d = np.asarray(pos) - x
            along, side, height = float(d @ closing), float(d @ across), float(d @ up)
            half_along = self._half_width(body, orn, closing)
            half_across = self._half_width(body, orn, across)
            half_up = self._half_width(body, orn, up)
            between = along - half_along >= right - GRASP_TOLERANCE_M and along + half_along <= left + GRASP_TOLERANCE_M
            crossed = abs(side) <= half_across
            overlap = min(height + half_up, pad_high) - max(height - half_up, pad_low)
            if between and crossed and overlap >= GRASP_MIN_OVERLAP_M and abs(along) + abs(side) < best_d:
                best, best_d = name, abs(along) + abs(side)
        return best

    def _close_gripper(self) -> None:
        self._gripper_closed = True
        name = self._object_between_fingers()
        if name is None:
            self._finger_target = 0.0
            self.events.append((self.time, "gripper closed on nothing"))
        else:
            body = self._bodies[name]
            ee = p.getLinkState(self.robot, self._ee_link, physicsClientId=self.client)
            obj_pos, obj_orn = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)
            inv_pos, inv_orn = p.invertTransform(ee[0], ee[1])
            rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
            # Hold the object where it is between the fingers (COM frames, as pybullet's constraints use).
            self._constraint = p.createConstraint(
                self.robot,
                self._ee_link,
                body.uid,
                -1,
                p.JOINT_FIXED,
                [0, 0, 0],
                rel_pos,
                [0, 0, 0],
                rel_orn,
                [0, 0, 0, 1],
                physicsClientId=self.client,
            )
            p.changeConstraint(self._constraint, maxForce=500.0, physicsClientId=self.client)
            for link in self._gripper_links:
                p.setCollisionFilterPair(self.robot, body.uid, link, -1, 0, physicsClientId=self.client)
            _, quat = self._tcp_pose()
            half_along = self._half_width(body, obj_orn, _quat_matrix(quat)[:, 0])
            self._finger_target = min(gen3.GRIPPER_MAX_HALF_OPENING, half_along + 0.001)
            self._held = name
            self.events.append((self.time, f"grasped {name}"))
        self._apply_fingers()

    def _open_gripper(self) -> None:
        self._gripper_closed = False
        if self._held is not None:
            p.removeConstraint(self._constraint, physicsClientId=self.client)
            self._constraint = -1
            self._reenable = self._held
            self.events.append((self.time, f"released {self._held}"))
            self._held = None
        self._finger_target = gen3.GRIPPER_MAX_HALF_OPENING
        self._apply_fingers()

    def _maybe_reenable_collisions(self) -> None:
        # Collisions with a released object come back once the fingers are clear of it.
        if self._reenable is None:
            return
        uid = self._bodies[self._reenable].uid
        if self._finger_opening() > 2 * gen3.GRIPPER_MAX_HALF_OPENING - 0.004:
            close = p.getClosestPoints(self.robot, uid, 0.002, physicsClientId=self.client)
            if not close:
                for link in self._gripper_links:
                    p.setCollisionFilterPair(self.robot, uid, link, -1, 1, physicsClientId=self.client)
                self._reenable = None

    # ------------------------------------------------------------------ roommate

    def _run_roommate(self) -> None:
        assert self.scene is not None
        events = self.scene.roommate
        while self._events_done < len(events) and events[self._events_done].time_s <= self.time + 1e-9:
            ev = events[self._events_done]
            self._events_done += 1
            body = self._bodies[ev.object]
            th = self.scene.table.height
            if ev.action == "appear":
                if body.uid < 0:
                    self._spawn(body, ev.position, th)
                    self.events.append((self.time, f"roommate put {ev.object} on the table"))
            elif body.uid < 0 or self._held == ev.object:
                self.events.append((self.time, f"roommate could not move {ev.object} (absent or held)"))
            else:
                pos = [float(ev.position[0]), float(ev.position[1]), th + body.spec.height / 2.0 + 1e-4]
                orn = p.getQuaternionFromEuler([0.0, 0.0, body.spec.yaw])
                p.resetBasePositionAndOrientation(body.uid, pos, orn, physicsClientId=self.client)
                p.resetBaseVelocity(body.uid, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
                body.start_position = np.array(pos)
                self.events.append((self.time, f"roommate moved {ev.object}"))

    # ------------------------------------------------------------------ the World interface

    def step(self, command: WorldCommand, want_frame: bool = False) -> Observation:
        """Apply ``command`` for one control period (``self.dt`` s); render the wrist camera if ``want_frame``."""
        self._check_open()
        if self.scene is None:
            raise RuntimeError("call reset(scene) before step()")
        if command.gripper is GripperCommand.CLOSE and not self._gripper_closed:
            self._close_gripper()
        elif command.gripper is GripperCommand.OPEN and self._gripper_closed:
            self._open_gripper()
        if command.go_home and not self._homing:
            self._start_homing()
        if self._homing:
            v = self._homing_velocity()
            if not self._homing or self.time - self._homing_started > 30.0:
                self._homing = []
                self.events.append((self.time, "homing finished"))
        else:
            v = np.asarray(command.velocity, dtype=float).reshape(3)
            speed = float(np.linalg.norm(v))
            if speed > self.speed_limit_m_s:
                v = v * (self.speed_limit_m_s / speed)
        cap = max(self.speed_limit_m_s, self.home_speed_m_s) if self._homing else self.speed_limit_m_s
        self._set_joint_velocities(self._resolved_rate(v, cap))
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=self.client)
        self.time += self.dt
        if self.realtime:
            self._pace()
        self._maybe_reenable_collisions()
        self._run_roommate()
        self._update_status()
        obs = self._observe(want_frame)
        if self._writer is not None and self.time + 1e-9 >= self._next_video:
            self._write_video_frame(obs.frame)
            self._next_video += 1.0 / self._video_fps
        return obs

    def _pace(self) -> None:
        """Hold simulated time to the wall clock (``realtime``): sleep until the tick's wall time comes."""
        now = wallclock.monotonic()
        if self._wall_origin is None:
            self._wall_origin = now - self.time
        ahead = self._wall_origin + self.time - now
        if ahead > 0:
            wallclock.sleep(ahead)
        elif ahead < -0.5:  # fell behind (a slow frame): carry on from here instead of rushing to catch up
            self._wall_origin = now - self.time

    def _observe(self, want_frame: bool) -> Observation:
        x, quat = self._tcp_pose()
        frame = self.render_wrist() if want_frame else None
        return Observation(
            time=self.time,
            ee_position=x,
            ee_orientation=quat,
            gripper_closed=self._gripper_closed,
            homing=bool(self._homing),
            frame=frame,
            joint_positions=self._joint_positions(),
        )

    def status(self) -> TaskStatus:
        """Success, failure (with reason) or running; a decided outcome stays decided until ``reset``."""
        return self._status

    def stop(self) -> None:
        """Zero joint velocities now and cancel homing. Idempotent."""
        if self._closed or self.robot < 0 or not p.isConnected(self.client):
            return
        self._homing = []
        self._set_joint_velocities(np.zeros(7))
        # The integral is kept: it holds the arm against its sag; the reference is where the TCP is now.
        self._x_ref = self._tcp_pose()[0]

    def close(self) -> None:
        """Stop, finish the video, disconnect the physics server and remove the temporary URDF."""
        if self._closed:
            return
        self.stop()
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self._closed = True
        self._finalizer()

    # ------------------------------------------------------------------ status

    def _object_states(self) -> dict[str, ObjectState]:
        out = {}
        for name, body in self._bodies.items():
            if body.uid >= 0:
                pos, orn = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)
                out[name] = ObjectState(
                    name, body.spec.kind, np.array(pos), np.array(orn), _tilt_deg(orn), True, self._held == name
                )
            else:
                absent = np.full(3, np.nan)
                out[name] = ObjectState(name, body.spec.kind, absent, np.array([0, 0, 0, 1.0]), 0.0, False, False)
        return out

    def _on_placement(self, state: ObjectState, placement_index: int) -> bool:
        assert self.scene is not None
        pl = self.scene.placements[placement_index]
        surface = self.scene.placement_surface(pl)
        h = self._bodies[state.name].spec.height
        resting = abs(state.position[2] - (surface + h / 2.0)) <= PLACED_TOLERANCE_M
        near = float(np.linalg.norm(state.position[:2] - pl.position[:2])) <= pl.radius
        return (not state.held) and state.tilt_deg <= PLACED_TILT_DEG and resting and near

    def _success(self, states: dict[str, ObjectState]) -> bool:
        assert self.scene is not None
        rule = self.scene.success
        if rule.rule == "grasp_and_lift":
            name = rule.objects[0]
            st = states[name]
            return st.held and st.position[2] >= self._bodies[name].start_position[2] + rule.lift_m
        names = list(rule.objects)
        if not all(states[n].present for n in names):
            return False
        n_pl = len(self.scene.placements)
        ok = {n: [i for i in range(n_pl) if self._on_placement(states[n], i)] for n in names}
        # Each object on its own placement: a matching of distinct placements (a handful at most).
        return any(
            all(assign[k] in ok[n] for k, n in enumerate(names))
            for assign in itertools.permutations(range(n_pl), len(names))
        )

    def _update_status(self) -> None:
        if self._status.state is not TaskState.RUNNING or self.scene is None:
            return
        states = self._object_states()
        if self._success(states):
            self._status = TaskStatus(TaskState.SUCCESS)
            self.events.append((self.time, "success"))
            return
        lo, hi = self.scene.workspace_min, self.scene.workspace_max
        for st in states.values():
            if not st.present:
                continue
            if np.any(st.position < lo) or np.any(st.position > hi):
                where = ", ".join(f"{v:.2f}" for v in st.position)
                self._status = TaskStatus(TaskState.FAILURE, f"out of workspace: {st.name} at ({where}) m")
                break
            if not st.held and st.tilt_deg > TIP_LIMIT_DEG:
                self._status = TaskStatus(TaskState.FAILURE, f"tipped: {st.name} {st.tilt_deg:.0f} deg")
                break
        else:
            if self.time >= self._time_limit - 1e-9:
                self._status = TaskStatus(TaskState.FAILURE, f"time limit {self._time_limit:g} s reached")
        if self._status.state is TaskState.FAILURE:
            self.events.append((self.time, f"failure: {self._status.reason}"))

    # ------------------------------------------------------------------ privileged access

    def ground_truth(self) -> GroundTruth:
        """Every object's true pose, whether it is present and held (tests, oracle counter, simulated operator)."""
        self._check_open()
        return GroundTruth(self.time, self._object_states(), self._held)

    def true_object_count(self, crop_min: np.ndarray | None = None, crop_max: np.ndarray | None = None) -> int:
        """Objects on the table (present, not held) whose centre lies in the crop box (default: the scene's
        perception crop), i.e. what a perfect counter would report to VOSA."""
        assert self.scene is not None
        lo = self.scene.perception_crop_min if crop_min is None else np.asarray(crop_min)
        hi = self.scene.perception_crop_max if crop_max is None else np.asarray(crop_max)
        count = 0
        for st in self._object_states().values():
            if st.present and not st.held and np.all(st.position >= lo) and np.all(st.position <= hi):
                count += 1
        return count

    @property
    def held_object(self) -> str | None:
        return self._held

    # ------------------------------------------------------------------ cameras and video

    def _quiet_render(self, intr: CameraIntrinsics) -> bool:
        """Whether to silence this render: the EGL renderer prints on a client's first frames and at a new
        image size. Only those are silenced; later frames are not, so that a live display printing from
        another thread is not silenced with them."""
        key = (intr.width, intr.height)
        quiet = self._renders < QUIET_FIRST_RENDERS or key not in self._render_sizes
        self._renders += 1
        self._render_sizes.add(key)
        return quiet

    def render_wrist(self) -> RGBDFrame:
        """Render the wrist camera now: noisy metric depth (0 invalid), OpenCV pose, segmentation (body ids)."""
        pose = self.camera_pose()
        res = render(self.client, pose, self.intrinsics, self._renderer, quiet=self._quiet_render(self.intrinsics))
        rng = self._rng if self.depth_noise else None
        frame = RGBDFrame(
            rgb=res.rgb,
            depth=sensor_depth(res.depth, rng),
            intrinsics=self.intrinsics,
            base_T_camera=pose,
            time=self.time,
            segmentation=res.segmentation,
        )
        self._last_frame = frame
        return frame

    def overview_camera(self, width: int = 320, height: int = 240) -> tuple[np.ndarray, CameraIntrinsics]:
        """The fixed overview camera: base_T_camera (OpenCV axes) and intrinsics (about 60 degrees wide)."""
        intr = CameraIntrinsics(width, height, 0.87 * width, 0.87 * width, width / 2.0, height / 2.0)
        target = np.array([0.45, 0.05, 0.08])
        eye = np.array([1.45, 0.85, 0.95])
        return look_at(eye, target), intr

    def render_overview(self, width: int = 320, height: int = 240) -> tuple[np.ndarray, np.ndarray, CameraIntrinsics]:
        """Render the overview: rgb (H, W, 3) uint8, its base_T_camera and intrinsics."""
        pose, intr = self.overview_camera(width, height)
        quiet = self._quiet_render(intr)
        res = render(self.client, pose, intr, self._renderer, near=0.1, far=4.0, segmentation=False, quiet=quiet)
        return res.rgb, pose, intr

    def render_view(self, base_T_camera: np.ndarray, intrinsics: CameraIntrinsics, near: float = 0.05,
                    far: float = 8.0) -> RenderResult:
        """Render any camera now (base_T_camera in OpenCV axes, clipping planes in metres): noise-free rgb,
        depth and segmentation (body ids, -1 background). The participant's view and its tests use it."""
        quiet = self._quiet_render(intrinsics)
        return render(self.client, base_T_camera, intrinsics, self._renderer, near=near, far=far, quiet=quiet)

    def _open_video(self, path: str) -> None:
        import cv2

        w, h = self.intrinsics.width, self.intrinsics.height
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), self._video_fps, (2 * w, h))
        if not writer.isOpened():
            raise UserError(f"{path}: cannot write an MP4 video there")
        self._writer = writer

    def _write_video_frame(self, frame: RGBDFrame | None) -> None:
        import cv2

        w, h = self.intrinsics.width, self.intrinsics.height
        overview, _, _ = self.render_overview(w, h)
        # The video's own wrist render is noise-free and leaves the depth-noise stream untouched, so a
        # recorded attempt follows exactly the trajectory of an unrecorded one.
        if frame is not None:
            wrist = frame.rgb
        else:
            pose, quiet = self.camera_pose(), self._quiet_render(self.intrinsics)
            wrist = render(self.client, pose, self.intrinsics, self._renderer, segmentation=False, quiet=quiet).rgb
        both = np.concatenate([overview, wrist], axis=1)
        self._writer.write(cv2.cvtColor(both, cv2.COLOR_RGB2BGR))
