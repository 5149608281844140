"""A small kinematic world: the simulated world without physics, for the demo and the tests.

The end effector is a point that integrates the commanded velocity (capped at the speed limit) at the control
rate; the gripper is held level, pointing along +x, its fingers closing along y, as in the PyBullet world.
Closing holds the object standing between the open pads (the world's ``gripper``, study.worlds.gripper: 0.085 m
apart; every object is HALF_WIDTH_M wide either side of its centre, its height twice its centre's: objects stand
on the table at z = 0): its whole width inside the pads (within the gripper's grasp tolerance, 2 mm), the tool's
height within its height, and the pads (from the fingertips, 2 cm beyond the tool point, back along the
fingers' 7.5 cm) reaching at least the gripper's minimum overlap (5 mm) into it. A finger that comes more than
``KNOCK_OVERLAP_M`` into an object's width without it being between the pads knocks it (``knocked``: the PyBullet
world would push it over or away; a finger brushing its side only slides it, there as here). A held object
keeps its offset to the tool; released over a placement it rests there, elsewhere it drops to the table. A
held object cannot be pushed below a placement surface it is over (contact), and the tool cannot go below the
table. Go-home moves the tool back to the sensing pose at 10 cm/s (``homing`` while it does; the fingers are
not checked then: this return is a straight line, the PyBullet world's backs off first). A roommate schedule
makes objects appear or move at given times.

Success: with a ``reach`` zone in the scene, the tool point inside it (the demo: where two fingers could close
on the target), with the gripper closed too where the zone says so (``ReachZone.closed``: a reach-and-close
task; ``KinematicScene.reach_and_close`` builds one with no objects, the trial loop's tests' task); otherwise
every object of the plan on its placement (within 3 cm horizontally, 1 cm in height), or, for a grasp-and-lift
plan, the object held 5 cm above where it started. With a ``camera`` in the scene, a frame asked for is
ray-cast from ``vosa.synthetic``'s scene by a wrist camera that moves with the end effector (its orientation
held), with D435i-like depth noise.

Units: metres, seconds; base frame (x forward, y left, z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from study.simulated.plan import SubGoal
from study.worlds.base import GripperCommand, Observation, TaskState, TaskStatus, World, WorldCommand
from study.worlds.gripper import GEN3_GRIPPER, GripperGeometry
from study.worlds.task_judge import GroundTruth, ObjectState

if TYPE_CHECKING:
    from vosa.camera import CameraIntrinsics, RGBDFrame
    from vosa.synthetic import TableScene

HALF_WIDTH_M = 0.033
KNOCK_OVERLAP_M = 0.006
PLACE_RADIUS_M = 0.03
PLACED_HEIGHT_M = 0.01
LIFTED_M = 0.05
HOME_SPEED_M_S = 0.10
UPRIGHT = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class ReachZone:
    """Where the tool point must come: within ``radius_m`` of the vertical axis through ``center_xy`` (m) and
    between ``low_z`` and ``high_z`` (m), base frame. closed: the gripper must also be closed there (False: the
    tool point in the zone is enough)."""

    center_xy: tuple[float, float]
    radius_m: float
    low_z: float
    high_z: float
    closed: bool = False

    def contains(self, point: np.ndarray) -> bool:
        horizontal = math.hypot(point[0] - self.center_xy[0], point[1] - self.center_xy[1])
        return bool(horizontal <= self.radius_m and self.low_z <= point[2] <= self.high_z)


@dataclass(frozen=True)
class WristCamera:
    """A wrist camera on the kinematic tool: ``table`` (a ``vosa.synthetic.TableScene``) ray-cast with
    ``intrinsics`` from ``base_T_camera`` (4x4, OpenCV axes) moved to the end effector."""

    table: TableScene
    intrinsics: CameraIntrinsics
    base_T_camera: np.ndarray


@dataclass
class KinematicScene:
    """objects: name -> (3,) start position (the ones on the table at the start). plan: the sub-goals.
    home: (3,) the sensing pose's tool point. roommate: (time_s, name, (3,) position) events: the object appears
    there, or is moved there. reach: a zone whose entry is the success (None: the plan's placements).
    camera: the wrist camera frames are rendered with (None: no frames)."""

    objects: dict[str, np.ndarray]
    plan: list[SubGoal]
    home: np.ndarray = field(default_factory=lambda: np.array([0.28, 0.40, 0.09]))
    roommate: list[tuple[float, str, np.ndarray]] = field(default_factory=list)
    reach: ReachZone | None = None
    camera: WristCamera | None = None

    @classmethod
    def reach_and_close(cls, start: tuple[float, float, float], target: tuple[float, float, float],
                        radius_m: float, camera: WristCamera | None = None) -> KinematicScene:
        """A scene with nothing on the table: the tool starts at ``start`` (3,) and succeeds by closing the
        gripper within ``radius_m`` of ``target`` (3,) (horizontally, and within ``radius_m`` in height); metres,
        base frame. camera: as the scene's (None: no frames)."""
        zone = ReachZone((target[0], target[1]), radius_m, target[2] - radius_m, target[2] + radius_m, closed=True)
        return cls(objects={}, plan=[], home=np.array(start, dtype=float), reach=zone, camera=camera)

    @property
    def oracle_goals(self) -> np.ndarray:
        """(n, 3) the objects' start positions: a complete, exact oracle for SAG."""
        return np.array([np.asarray(p, dtype=float) for p in self.objects.values()])

    @property
    def placement_intents(self) -> np.ndarray:
        """(n, 3) the plan's placements."""
        places = [g.place_at for g in self.plan if g.place_at is not None]
        return np.array(places, dtype=float) if places else np.zeros((0, 3))

    @property
    def has_placing(self) -> bool:
        return any(g.place_at is not None for g in self.plan)


class KinematicWorld(World):
    """The kinematic world (see the module docstring); ``ground_truth()`` gives the objects on the table.

    control_rate_hz: ticks per second of its clock. speed_limit_m_s: the cap on the commanded speed.
    gripper: its gripper (the one whoever builds it gives the simulated participant). stops: ``stop`` calls.
    """

    def __init__(self, control_rate_hz: float = 10.0, speed_limit_m_s: float = 0.05,
                 gripper: GripperGeometry = GEN3_GRIPPER) -> None:
        self.control_rate_hz = control_rate_hz
        self.gripper = gripper
        self.speed_limit = speed_limit_m_s
        self.stops = 0
        self.knocked: set[str] = set()

    def reset(self, scene: object, *, seed: int | None = None, time_limit_s: float | None = None) -> Observation:
        """Lay out ``scene`` (a ``KinematicScene``); ``seed`` seeds the depth noise of its frames."""
        if not isinstance(scene, KinematicScene):
            raise TypeError(f"the kinematic world lays out a KinematicScene, not {type(scene).__name__}")
        self.scene = scene
        self.ticks = 0
        self.time = 0.0
        self.ee = scene.home.astype(float).copy()
        self.closed = False
        self.homing = False
        self.held: str | None = None
        self.knocked = set()
        self.offset = np.zeros(3)
        self.objects = {k: np.asarray(v, dtype=float).copy() for k, v in scene.objects.items()}
        self.start = {k: v.copy() for k, v in self.objects.items()}
        self._events = sorted(scene.roommate, key=lambda e: e[0])
        self._frame_rng = np.random.default_rng(seed)
        return self._observe(None)

    def _observe(self, frame: RGBDFrame | None) -> Observation:
        return Observation(self.time, self.ee.copy(), np.array(UPRIGHT), self.closed, self.homing, frame=frame)

    def ground_truth(self) -> GroundTruth:
        """The objects on the table now (upright: it does not tip them), as the simulation reports them."""
        upright = np.array(UPRIGHT)
        states = {k: ObjectState(k, "can", v.copy(), upright, 0.0, present=True, held=k == self.held)
                  for k, v in self.objects.items()}  # fmt: skip
        return GroundTruth(self.time, states, self.held)

    def _place_below(self, name: str) -> np.ndarray | None:
        for goal in self.scene.plan:
            if goal.place_at is not None and np.linalg.norm(self.objects[name][:2] - goal.place_at[:2]) < 0.03:
                return np.asarray(goal.place_at, dtype=float)
        return None

    def step(self, command: WorldCommand, want_frame: bool = False) -> Observation:
        dt = 1.0 / self.control_rate_hz
        while self._events and self._events[0][0] <= self.time + 1e-9:
            _, name, pos = self._events.pop(0)
            if name != self.held:
                self.objects[name] = np.asarray(pos, dtype=float).copy()
                self.start.setdefault(name, self.objects[name].copy())
        self._gripper(command.gripper)
        if command.go_home and not self.closed:
            self.homing = True
        if self.homing:
            self._home(dt)
        else:
            v = np.asarray(command.velocity, dtype=float)
            n = float(np.linalg.norm(v))
            if n > self.speed_limit:
                v = v / n * self.speed_limit
            new = self.ee + v * dt
            new[2] = max(new[2], 0.0)
            if self.held is not None:
                place = self._place_below(self.held)
                if place is not None:
                    new[2] = max(new[2], place[2] + self.offset[2])  # the object sits on the placement
            self.ee = new
        if self.held is not None:
            self.objects[self.held] = self.ee - self.offset
        elif not self.closed and not self.homing:
            self._knock()  # the operator's own motion (this return is a straight line, not the world's)
        self.ticks += 1
        # An integer tick count keeps the clock exact: 137 ticks at 10 Hz are 13.7 s, not 13.69999.
        self.time = self.ticks / self.control_rate_hz
        return self._observe(self._frame() if want_frame else None)

    def _gripper(self, action: GripperCommand) -> None:
        """Close on the object between the pads (if any), or open and let the held object down."""
        if action is GripperCommand.CLOSE and not self.closed:
            self.closed = True
            between = [(abs(p[1] - self.ee[1]), k) for k, p in self.objects.items() if self._between(p)]
            if between:
                self.held = min(between)[1]
                self.offset = self.ee - self.objects[self.held]
        elif action is GripperCommand.OPEN and self.closed:
            self.closed = False
            if self.held is not None:
                place = self._place_below(self.held)
                if place is not None and np.linalg.norm(self.objects[self.held][:2] - place[:2]) < PLACE_RADIUS_M:
                    self.objects[self.held][2] = place[2]
                else:
                    self.objects[self.held][2] = self.start[self.held][2]
                self.held = None

    def _home(self, dt: float) -> None:
        err = self.scene.home - self.ee
        d = float(np.linalg.norm(err))
        step = HOME_SPEED_M_S * dt
        if d <= step:
            self.ee = self.scene.home.astype(float).copy()
            self.homing = False
        else:
            self.ee = self.ee + err / d * step

    def _frame(self) -> RGBDFrame | None:
        camera = self.scene.camera
        if camera is None:
            return None
        from vosa.synthetic import render

        pose = np.array(camera.base_T_camera, dtype=float)
        pose[:3, 3] = self.ee  # the wrist camera moves with the end effector, its orientation held
        return render(camera.table, camera.intrinsics, pose, rng=self._frame_rng, time=self.time)

    def _between(self, pos: np.ndarray) -> bool:
        g = self.gripper
        tips = self.ee[0] + g.fingertip_reach_m
        inside_pads = abs(pos[1] - self.ee[1]) + HALF_WIDTH_M <= g.half_opening_m + g.grasp_tolerance_m
        overlap = min(tips, pos[0] + HALF_WIDTH_M) - max(tips - g.finger_length_m, pos[0] - HALF_WIDTH_M)
        return bool(inside_pads and 0.0 <= self.ee[2] <= 2.0 * pos[2] and overlap >= g.grasp_min_overlap_m)

    def _knock(self) -> None:
        """Objects a finger has come into (from the front or the side) without standing between the pads."""
        g = self.gripper
        tips = self.ee[0] + g.fingertip_reach_m
        for name, pos in self.objects.items():
            if name == self.held or name in self.knocked or self.ee[2] > 2.0 * pos[2]:
                continue
            along = tips > pos[0] - HALF_WIDTH_M and tips - g.finger_length_m < pos[0] + HALF_WIDTH_M
            dy = abs(pos[1] - self.ee[1])
            pad, outer = g.half_opening_m + g.grasp_tolerance_m, g.outer_half_width_m
            finger = dy + HALF_WIDTH_M > pad + KNOCK_OVERLAP_M and dy - HALF_WIDTH_M < outer - KNOCK_OVERLAP_M
            if along and finger:
                self.knocked.add(name)

    def status(self) -> TaskStatus:
        reach = self.scene.reach
        if reach is not None:
            inside = reach.contains(self.ee) and (self.closed or not reach.closed)
            return TaskStatus(TaskState.SUCCESS if inside else TaskState.RUNNING)
        done = []
        for goal in self.scene.plan:
            pos = self.objects.get(goal.object_name)
            if pos is None:
                done.append(False)
            elif goal.place_at is None:
                done.append(self.held == goal.object_name and pos[2] - self.start[goal.object_name][2] >= LIFTED_M)
            else:
                on = np.linalg.norm(pos[:2] - goal.place_at[:2]) < PLACE_RADIUS_M
                level = abs(pos[2] - goal.place_at[2]) < PLACED_HEIGHT_M
                done.append(bool(on and level) and self.held != goal.object_name)
        return TaskStatus(TaskState.SUCCESS if all(done) else TaskState.RUNNING)

    def stop(self) -> None:
        self.stops += 1
