"""The PyBullet simulation of the study: our Gen3 model, a wrist RGB-D camera and the task scene in a room.

``PyBulletWorld`` implements ``study.worlds.base.World`` and composes three parts: the scene builder
(``study.worlds.sim_scene``: the room, the table, fixtures and objects), the arm controller
(``study.worlds.sim_arm``: resolved-rate control holding the level tool orientation of the authors' sensing
pose, and their back-off-then-joint-move return to it) and the task judge (``study.worlds.task_judge``:
success and failure from the objects' states). The gripper, the roommate, the cameras and the video are
here. Each world owns its own physics client (several worlds in one process do not interfere). Physics
runs at 240 Hz in fixed steps; ``step`` advances one control period (``round(240 / control_rate_hz)``
physics steps: 0.1 s at 10 Hz, 1/30 s at 30 Hz).

The gripper is level and points forward (tool axis along base +x); its fingers close along base y. An
object is grasped when it stands between the open fingers, entered from the front: its whole extent along
the closing axis inside the pads, the pads' centre line crossing it vertically, and the pads reaching at
least ``GRASP_MIN_OVERLAP_M`` into it along x. A finger that lands on an object holds nothing.

``reset`` empties the physics server and restarts every piece of the controller's and gripper's state, so
one world can serve a whole session: an attempt runs bit for bit as it would in a new world.

Frames: base (x forward, y left, z up, origin at the base of joint 1); the TCP between the finger pads;
the wrist camera in OpenCV axes (x right, y down, z forward), so ``vosa.perception.perceive`` runs on
its frames unchanged.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
import time as wallclock
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from study.errors import UserError
from study.scenes import Scene, SceneObject
from study.worlds import gen3
from study.worlds.base import GripperCommand, Observation, TaskState, TaskStatus, World, WorldCommand
from study.worlds.sim_arm import ArmController, quat_matrix
from study.worlds.sim_quiet import Held, KinematicTicks
from study.worlds.sim_render import (
    FAR_PLANE_M,
    NEAR_PLANE_M,
    RenderResult,
    choose_renderer,
    connect,
    disconnect,
    look_at,
    p,
    render,
    sensor_depth,
)
from study.worlds.sim_scene import build_static, spawn_object
from study.worlds.sim_settings import SimSettings, default_settings
from study.worlds.task_judge import GroundTruth, ObjectState, TaskJudge, tilt_from_quaternion
from vosa.arrays import norm
from vosa.camera import CameraIntrinsics, RGBDFrame

if TYPE_CHECKING:
    import cv2  # imported where videos are written: a world without video never loads OpenCV

PHYSICS_HZ = 240.0  # the physics rate of both presets (``SimSettings.physics_hz``)
DEFAULT_TIME_LIMIT_S = 300.0
FINGER_FORCE = 40.0  # N
# Grasp: the object's extent along the closing axis may pass the pads' inner faces by this much (m), and
# the pads must reach this far (m) into it along the tool axis (the gripper's, study.worlds.gripper).
GRASP_TOLERANCE_M = gen3.GRIPPER.grasp_tolerance_m
GRASP_MIN_OVERLAP_M = gen3.GRIPPER.grasp_min_overlap_m
QUIET_FIRST_RENDERS = 4  # renders silenced at first (the EGL renderer prints "ven = ..." on the first two)


@dataclass
class _Body:
    spec: SceneObject
    uid: int = -1
    start_position: np.ndarray | None = None


def _frozen(values: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """A read-only float array of ``values``: an ``ObjectState`` is shared by the ticks its object stands still."""
    out = np.array(values, dtype=float)
    out.flags.writeable = False
    return out


def _release(client: int, tmpdir: str) -> None:
    """Disconnect a world's physics client (quietly) and remove its temporary files."""
    disconnect(client)
    shutil.rmtree(tmpdir, True)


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
    home_speed_m_s: the speed of the back-off that starts the return to the sensing pose (3 s of it).
    settings: how the physics and the rendering are spent (``study.worlds.sim_settings``; default
    ``default_settings()``: the ``FULL`` preset unless ``VOSA_SIM_SETTINGS`` names another). Its solver
    iterations: the arm's joint velocity motors are constraints of the solver: with 10 the arm reaching for the
    shelving drink (0.86 m from the base) could not lift the 0.45 kg bottle, and with 30 it sagged at the top of
    its reach; 50 hold it within 1 cm. Free motion does with 10, so the 50 cost only while holding
    (``benchmarks/bench_sim.py`` prints the figures).

    ``gripper``: the gripper's geometry (``study.worlds.gripper``, the one gen3 builds the fingers from); whoever
    builds this world gives it to the simulated participant.
    """

    gripper = gen3.GRIPPER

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
        home_speed_m_s: float = 0.05,
        video_fps: float = 5.0,
        realtime: bool = False,
        settings: SimSettings | None = None,
    ) -> None:
        self.settings = default_settings() if settings is None else settings
        physics_hz = self.settings.physics_hz
        if control_rate_hz <= 0 or control_rate_hz > physics_hz:
            raise ValueError(f"control_rate_hz must be in (0, {physics_hz:g}], got {control_rate_hz}")
        if renderer not in ("auto", "egl", "tiny"):
            raise ValueError(f"renderer must be auto, egl or tiny, got {renderer!r}")
        self.control_rate_hz = float(control_rate_hz)
        self.substeps = max(1, round(physics_hz / control_rate_hz))
        self.dt = self.substeps / physics_hz
        self.speed_limit_m_s = float(speed_limit_m_s)
        self.home_speed_m_s = float(home_speed_m_s)
        self.intrinsics = CameraIntrinsics.d435i_color(camera_width, camera_height)
        self.seed = seed
        self.depth_noise = depth_noise
        self.default_time_limit_s = time_limit_s
        self.solver_iterations = self.settings.solver_iterations
        self.held_solver_iterations = self.settings.held_solver_iterations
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
        try:
            self.renderer_name, self._renderer, self._shadow_pass = choose_renderer(
                self.client, renderer, gui, self.settings.wrist_shadows, self.settings.name,
                self.settings.render_threads)
        except UserError:
            self._closed = True
            self._finalizer()
            raise
        self._video_path = video_path
        self._video_fps = video_fps
        self._writer: cv2.VideoWriter | None = None
        self._renders = 0
        self._render_sizes: set[tuple[int, int]] = set()
        self.scene: Scene | None = None
        self.robot = -1
        self._kinematic: KinematicTicks | None = None  # quiet ticks, when the settings ask for them
        self._static_uids: list[int] = []  # the table, the fixtures, the room
        self._states: dict[str, ObjectState] | None = None  # this tick's object states, read once
        self.time = 0.0
        self._status = TaskStatus(TaskState.RUNNING)
        self.events: list[tuple[float, str]] = []

    # ------------------------------------------------------------------ setup

    def _setup_physics(self) -> None:
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / self.settings.physics_hz, physicsClientId=c)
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

    def _spawn(self, body: _Body, xy: np.ndarray, table_h: float) -> None:
        body.uid = spawn_object(self.client, body.spec, xy, table_h)
        body.start_position = np.array(p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)[0])
        self._uid_to_name[body.uid] = body.spec.name

    def sensing_joint_positions(self, scene: Scene) -> np.ndarray:
        """(7,) rad: the scene's sensing posture (the authors' reset angles), a copy."""
        return np.asarray(scene.sensing_joints, dtype=float).copy()

    def reset(
        self,
        scene: Scene,
        *,
        seed: int | None = None,
        time_limit_s: float | None = None,
        video_path: str | None = None,
    ) -> Observation:
        """Lay out ``scene`` (a ``study.scenes.Scene``), put the arm at its sensing pose, restart the clock.

        seed: the depth-noise seed (default: the constructor's). time_limit_s: this attempt's limit in seconds
        of simulated time (default: the constructor's, else the scene's ``time_limit_s``). video_path: record
        this attempt to that MP4 (default: the constructor's ``video_path``, rewritten on every reset; None
        there: no video).
        """
        if not isinstance(scene, Scene):
            raise TypeError(f"expected a study.scenes.Scene, got {type(scene).__name__}")
        self._check_open()
        q_home = self.sensing_joint_positions(scene)
        # One session keeps one world for every attempt: nothing of the last attempt may reach this one.
        # The physics server is emptied (bodies, constraints, motors, collision filters, solver state) and
        # every piece of the controller's and the gripper's state starts over, as in a new world.
        self._clear_attempt_state()
        self.scene = scene
        self._setup_physics()
        self._load_robot(q_home)
        self.arm = ArmController(
            self.client, self.robot, self._arm, self._tcp_link, self._movable, self.dt, self.home_speed_m_s,
            one_svd=self.settings.one_svd_solve,
        )
        self._judge = TaskJudge(scene)
        th = scene.table.height
        built = build_static(self.client, scene)
        self._static_uids = [built.table, *built.fixtures.values(), *built.room]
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
        self.arm.set_joint_velocities(np.zeros(7))
        # Let the objects settle on the table before the clock starts.
        for _ in range(12):
            p.stepSimulation(physicsClientId=self.client)
        for body in self._bodies.values():
            if body.uid >= 0:
                pos = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)[0]
                body.start_position = np.array(pos)
        self.arm.reset(q_home)
        if self.settings.kinematic_free_space:
            self._kinematic = KinematicTicks(self.client, self.robot, self.arm, self._static_uids, self.settings,
                                             self.dt)
        self._states = None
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
        # The held object's pose in the end-effector link's COM frame (the grasp constraint's), for quiet ticks.
        self._held_offset: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self._held_quiet: tuple[tuple[tuple[float, ...], tuple[float, ...]], Held] | None = None  # offset, its Held
        # Quiet ticks (settings.kinematic_free_space): consecutive dynamic ticks each object ended at rest.
        self._kinematic = None
        self._states = None
        # Per object: the pose and grasp its last ObjectState was made for, and that state (_object_states).
        self._state_memo: dict[str, tuple[object, bool, ObjectState]] = {}
        # After a quiet tick: the TCP pose and joint positions it left (KinematicTicks.settled), for _observe.
        self._settled: tuple[tuple[float, ...], tuple[float, ...], list[float]] | None = None
        self.quiet_ticks = 0
        self.dynamic_ticks = 0
        # The arm controller and the judge are not cleared here: reset makes them anew for each attempt's robot
        # and scene.
        self._next_video = 0.0
        if self._writer is not None:  # the previous attempt's video is complete
            self._writer.release()
            self._writer = None

    # ------------------------------------------------------------------ state

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this PyBulletWorld is closed")

    def _tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.arm.tcp_pose()

    def camera_pose(self) -> np.ndarray:
        """base_T_camera (4x4): the wrist camera's optical frame (OpenCV axes) now."""
        ls = p.getLinkState(self.robot, self._cam_link, computeForwardKinematics=True, physicsClientId=self.client)
        t = np.eye(4)
        t[:3, :3] = quat_matrix(ls[5])
        t[:3, 3] = ls[4]
        return t

    def _finger_opening(self) -> float:
        states = p.getJointStates(self.robot, self._fingers, physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    # ------------------------------------------------------------------ control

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

    # ------------------------------------------------------------------ gripper

    def _pad_positions(self) -> tuple[float, float]:
        """Where the two finger pads' inner faces are now, in m along the TCP's closing (x) axis from the TCP:
        (left, +q_left) and (right, -q_right)."""
        left, right = (s[0] for s in p.getJointStates(self.robot, self._fingers, physicsClientId=self.client))
        return float(left), -float(right)

    def _half_width(
        self, body: _Body, orn: tuple[float, ...], axis: np.ndarray, band: np.ndarray | None = None
    ) -> float:
        """Half the extent (m) of ``body``'s solid, at orientation ``orn``, along the unit ``axis`` (base frame).

        band: the unit axis across the finger pads; then only the slab of the solid the pads span (half a
        finger's width either side of the TCP along ``band``) counts, so that a tall can's 1-degree tilt of
        the held orientation does not widen it by its whole height.
        """
        r = quat_matrix(orn)
        half_sizes = body.spec.size / 2.0
        if body.spec.kind == "box":
            axes, halves = [r[:, 0], r[:, 1], r[:, 2]], [half_sizes[0], half_sizes[1], half_sizes[2]]
            radial = 0.0
        else:  # a cylinder: its axis, and its radius across it
            axes, halves = [r[:, 2]], [half_sizes[2]]
            cos = abs(float(r[:, 2] @ axis))
            radial = float(half_sizes[0] * math.sqrt(max(0.0, 1.0 - cos * cos)))
        if band is not None:
            k = int(np.argmax([abs(float(a @ band)) for a in axes]))
            halves[k] = min(halves[k], gen3.GRIPPER_FINGER_WIDTH / 2.0)
        return radial + float(sum(h * abs(float(a @ axis)) for a, h in zip(axes, halves, strict=True)))

    def _object_between_fingers(self) -> str | None:
        """The object standing between the finger pads (None: closing would hold nothing).

        In the TCP's frame (x the closing axis, y across the fingers, z the tool axis; held level: base y,
        base z and base x). Along the closing axis the object's whole extent (centre offset +- its radius or
        half width) must lie between the pads' inner faces, within ``GRASP_TOLERANCE_M``: an object that a
        finger lands on is not between them. Across the fingers, the pads' centre line must cross the object
        (for the level gripper: the TCP's height within the object's). Along the tool axis the pads must
        reach at least ``GRASP_MIN_OVERLAP_M`` into the object (entered from the front). Of several, the one
        nearest the TCP.
        """
        x, quat = self._tcp_pose()
        r = quat_matrix(quat)
        closing, across, back = r[:, 0], r[:, 1], -r[:, 2]  # back: from the fingertips toward the palm
        left, right = self._pad_positions()
        # The pads span from the fingertips (2 cm beyond the TCP) back along the fingers' length.
        pad_near, pad_far = self.gripper.pad_span_m
        best, best_d = None, math.inf
        for name, body in self._bodies.items():
            if body.uid < 0:
                continue
            pos, orn = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client)
            d = np.asarray(pos) - x
            along, side, depth = float(d @ closing), float(d @ across), float(d @ back)
            half_along = self._half_width(body, orn, closing, band=across)
            half_across = self._half_width(body, orn, across)
            half_back = self._half_width(body, orn, back)
            between = along - half_along >= right - GRASP_TOLERANCE_M and along + half_along <= left + GRASP_TOLERANCE_M
            crossed = abs(side) <= half_across
            overlap = min(depth + half_back, pad_far) - max(depth - half_back, pad_near)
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
            self._held_offset = (tuple(rel_pos), tuple(rel_orn))
            for link in self._gripper_links:
                p.setCollisionFilterPair(self.robot, body.uid, link, -1, 0, physicsClientId=self.client)
            _, quat = self._tcp_pose()
            r = quat_matrix(quat)
            half_along = self._half_width(body, obj_orn, r[:, 0], band=r[:, 1])
            self._finger_target = min(gen3.GRIPPER_MAX_HALF_OPENING, half_along + 0.001)
            self._held = name
            self._set_solver_iterations(self.held_solver_iterations)
            self.events.append((self.time, f"grasped {name}"))
        self._apply_fingers()

    def _set_solver_iterations(self, iterations: int) -> None:
        p.setPhysicsEngineParameter(numSolverIterations=iterations, physicsClientId=self.client)

    def _open_gripper(self) -> None:
        self._gripper_closed = False
        if self._held is not None:
            p.removeConstraint(self._constraint, physicsClientId=self.client)
            self._constraint = -1
            self._reenable = self._held
            self.events.append((self.time, f"released {self._held}"))
            self._held = None
            self._held_offset = None
            self._set_solver_iterations(self.solver_iterations)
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
                if self._kinematic is not None:
                    self._kinematic.disturbed(body.uid)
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
        if command.go_home and not self.arm.homing:
            self.arm.start_homing(self.time)
            self.events.append((self.time, "homing started"))
        v = np.asarray(command.velocity, dtype=float).reshape(3)
        speed = norm(v)
        if speed > self.speed_limit_m_s:
            v = v * (self.speed_limit_m_s / speed)
        event = self.arm.step(v, self.speed_limit_m_s, self.time)
        if event is not None:
            self.events.append((self.time, event))
        self._states = None
        self._settled = None
        if self._quiet_tick():
            self.quiet_ticks += 1
            assert self._kinematic is not None
            self._settled = self._kinematic.settled()
        else:
            for _ in range(self.substeps):
                p.stepSimulation(physicsClientId=self.client)
            self.dynamic_ticks += 1
            if self._kinematic is not None:
                self._kinematic.count_rest(self._free_objects())
        self.time += self.dt
        if self.realtime:
            self._pace()
        self._maybe_reenable_collisions()
        self._run_roommate()
        self._states = None
        self._update_status()
        obs = self._observe(want_frame)
        if self._writer is not None and self.time + 1e-9 >= self._next_video:
            self._write_video_frame(self._writer, obs.frame)
            self._next_video += 1.0 / self._video_fps
        return obs

    # ------------------------------------------------------------------ quiet ticks (SimSettings)

    def _free_objects(self) -> list[int]:
        """Body ids of the objects on the scene that are not held."""
        return [b.uid for n, b in self._bodies.items() if b.uid >= 0 and n != self._held]

    def _quiet_tick(self) -> bool:
        """Run this tick kinematically if it is quiet (``study.worlds.sim_quiet``); whether it was."""
        if self._kinematic is None or self._reenable is not None:  # a released object may still touch a finger
            return False
        for state in p.getJointStates(self.robot, self._fingers, physicsClientId=self.client):
            if abs(state[0] - self._finger_target) > self.settings.finger_tolerance_m:
                return False
        if self._held is None or self._held_offset is None:
            return self._kinematic.try_tick(self._free_objects())
        # One Held per grasp: made on the grasp's first quiet tick, for the offset that grasp recorded.
        if self._held_quiet is None or self._held_quiet[0] is not self._held_offset:
            body = self._bodies[self._held]
            reach = float(np.linalg.norm(self._held_offset[0]) + np.linalg.norm(body.spec.size) / 2.0)
            held = Held(body.uid, self._ee_link, *self._held_offset, reach,
                        frozenset({*self._gripper_links, self._tcp_link, self._cam_link}))
            self._held_quiet = (self._held_offset, held)
        return self._kinematic.try_tick(self._free_objects(), self._held_quiet[1])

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
        # After a quiet tick the arm stands where it left it (nothing since moves the arm): its pose is known.
        if self._settled is not None:
            x, quat, q = np.array(self._settled[0]), np.array(self._settled[1]), np.array(self._settled[2])
        else:
            (x, quat), q = self._tcp_pose(), self.arm.joint_positions()
        frame = (self.render_wrist(segmentation=self.settings.wrist_segmentation, shadows=self.settings.wrist_shadows)
                 if want_frame else None)
        return Observation(
            time=self.time,
            ee_position=x,
            ee_orientation=quat,
            gripper_closed=self._gripper_closed,
            homing=self.arm.homing,
            frame=frame,
            joint_positions=q,
        )

    def status(self) -> TaskStatus:
        """Success, failure (with reason) or running; a decided outcome stays decided until ``reset``."""
        return self._status

    def stop(self) -> None:
        """Zero joint velocities now and cancel homing. Idempotent."""
        if self._closed or self.robot < 0 or not p.isConnected(self.client):
            return
        self.arm.stop()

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
        """Every object's state now; read from the physics once per tick (the judge and ``ground_truth`` share it)."""
        if self._states is not None:
            return self._states
        out = {}
        for name, body in self._bodies.items():
            pose = p.getBasePositionAndOrientation(body.uid, physicsClientId=self.client) if body.uid >= 0 else None
            held = self._held == name
            known = self._state_memo.get(name)
            # An object that has not moved (frozen in quiet ticks, at rest, absent) keeps its state object: the
            # same values, and the judge's verdicts on it are kept with it.
            if known is not None and known[0] == pose and known[1] == held:
                out[name] = known[2]
                continue
            if pose is not None:
                pos, orn = pose
                state = ObjectState(name, body.spec.kind, _frozen(pos), _frozen(orn), tilt_from_quaternion(orn), True,
                                    held)
            else:
                state = ObjectState(name, body.spec.kind, _frozen(np.full(3, np.nan)), _frozen((0, 0, 0, 1.0)), 0.0,
                                    False, False)
            self._state_memo[name] = (pose, held, state)
            out[name] = state
        self._states = out
        return out

    def _update_status(self) -> None:
        if self._status.state is not TaskState.RUNNING or self.scene is None:
            return
        starts = {n: b.start_position for n, b in self._bodies.items() if b.start_position is not None}
        self._status = self._judge.judge(self._object_states(), starts, self.time, self._time_limit)
        if self._status.state is TaskState.SUCCESS:
            self.events.append((self.time, "success"))
        elif self._status.state is TaskState.FAILURE:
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

    def _render(self, pose: np.ndarray, intr: CameraIntrinsics, *, near: float = NEAR_PLANE_M,
                far: float = FAR_PLANE_M, segmentation: bool = True, shadows: bool = True) -> RenderResult:
        """``render`` from this world's client, with the EGL renderer's shadow pass on or off (``shadows``; off
        for this render alone: every other render in the process keeps the plugin's default). Never on a closed
        world: the switch writes into the plugin, which the world's client kept loaded."""
        self._check_open()
        return render(self.client, pose, intr, self._renderer, near=near, far=far, segmentation=segmentation,
                      quiet=self._quiet_render(intr), without_shadow_pass=None if shadows else self._shadow_pass)

    def render_wrist(self, segmentation: bool = True, shadows: bool = True) -> RGBDFrame:
        """Render the wrist camera now: noisy metric depth (0 invalid), OpenCV pose, and the segmentation (body
        ids) unless ``segmentation`` is False (then the frame has none: None). shadows: with the EGL renderer's
        shadow pass (``SimSettings.wrist_shadows``)."""
        pose = self.camera_pose()
        res = self._render(pose, self.intrinsics, segmentation=segmentation, shadows=shadows)
        depth = sensor_depth(res.depth, self._rng if self.depth_noise else None)
        return RGBDFrame(rgb=res.rgb, depth=depth, intrinsics=self.intrinsics, base_T_camera=pose, time=self.time,
                         segmentation=res.segmentation if segmentation else None)

    def overview_camera(self, width: int = 320, height: int = 240) -> tuple[np.ndarray, CameraIntrinsics]:
        """The fixed overview camera: base_T_camera (OpenCV axes) and intrinsics (about 60 degrees wide).

        High behind the robot's left shoulder, looking forward over the table the way the gripper points: the
        objects are seen with the arm's approach from their front, the pedestals and the shelf to the right."""
        intr = CameraIntrinsics(width, height, 0.87 * width, 0.87 * width, width / 2.0, height / 2.0)
        target = np.array([0.70, 0.05, 0.0])
        eye = np.array([-0.30, 1.10, 1.30])
        return look_at(eye, target), intr

    def render_overview(self, width: int = 320, height: int = 240) -> tuple[np.ndarray, np.ndarray, CameraIntrinsics]:
        """Render the overview: rgb (H, W, 3) uint8, its base_T_camera and intrinsics."""
        pose, intr = self.overview_camera(width, height)
        res = self._render(pose, intr, near=0.1, far=4.0, segmentation=False)
        return res.rgb, pose, intr

    def render_view(self, base_T_camera: np.ndarray, intrinsics: CameraIntrinsics, near: float = 0.05,
                    far: float = 8.0) -> RenderResult:
        """Render any camera now (base_T_camera in OpenCV axes, clipping planes in metres): noise-free rgb,
        depth and segmentation (body ids, -1 background). The participant's view and its tests use it."""
        return self._render(base_T_camera, intrinsics, near=near, far=far)

    def _open_video(self, path: str) -> None:
        import cv2

        w, h = self.intrinsics.width, self.intrinsics.height
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), self._video_fps, (2 * w, h))
        if not writer.isOpened():
            raise UserError(f"{path}: cannot write an MP4 video there")
        self._writer = writer

    def _write_video_frame(self, writer: cv2.VideoWriter, frame: RGBDFrame | None) -> None:
        import cv2

        w, h = self.intrinsics.width, self.intrinsics.height
        overview, _, _ = self.render_overview(w, h)
        # The video's own wrist render is noise-free and leaves the depth-noise stream untouched, so a
        # recorded attempt follows exactly the trajectory of an unrecorded one.
        if frame is not None:
            wrist = frame.rgb
        else:
            wrist = self._render(self.camera_pose(), self.intrinsics, segmentation=False).rgb
        both = np.concatenate([overview, wrist], axis=1)
        writer.write(cv2.cvtColor(both, cv2.COLOR_RGB2BGR))
