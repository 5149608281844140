"""``vosa-study demo``: the VOSA method end to end on generated scenes, without a simulator.

For each of N random tabletop scenes (``vosa.synthetic``: 2-4 boxes and cylinders, ray-cast RGB-D at 320x240
with D435i-like depth noise and dropouts), one object is the user's target. Under each treatment a scripted
user drives a kinematic end effector from the sensing pose to the target through the real joystick mapping
(``vosa.joystick``) and the real policy (``vosa.assistance``); the end effector integrates the commanded
velocity at 10 Hz (this is not the PyBullet world: no arm, no contact, no grasp). VOSA perceives at 2 Hz from
a wrist camera that moves with the end effector, and holds its intents once the end effector is
``SENSING_RADIUS_M`` from the sensing pose (the authors' rule: nearer, the camera sees the objects only in
part); SAG gets the true object centres (a complete, exact oracle); Teleop gets nothing. The frames are
160x120 perceived at stride 1 (as dense as the simulation's 320x240 at stride 2, at a quarter of the cost).

The scripted user pushes the stick at full deflection toward the target in the x-y mode until it is above
it, switches to the z mode with B and descends toward the target's centre; it lets go while the arm moves
toward the target by itself (the user hands control over) and takes the stick again when the arm stops or
heads elsewhere. An attempt succeeds when the end effector enters the target's grasp zone: within
``REACH_TOLERANCE_M`` of its vertical axis, between ``GRASP_MIN_HEIGHT_M`` above the table and
``GRASP_TOP_MARGIN_M`` under its top (where two fingers could close on it).

Printed per treatment: objects found vs true (at the sensing pose), the perceived centroids' horizontal
error against the objects' true footprint centres, time to reach, input magnitude (sum of ||u_h|| per 10 Hz
tick, the authors' measure) and the mean alpha. Deterministic for a given seed. VOSA's centroids are those
of the visible surface (higher than the objects' centres, and nearer the camera), so its arm enters the
grasp zone sooner than SAG's, which aims at the true centre: a property of this demo's success rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import typer

from study.errors import UserError

if TYPE_CHECKING:
    from vosa.joystick import JoystickState
    from vosa.synthetic import TableScene

CONTROL_RATE_HZ = 10.0
TIME_LIMIT_S = 60.0
REACH_TOLERANCE_M = 0.025
GRASP_MIN_HEIGHT_M = 0.02
GRASP_TOP_MARGIN_M = 0.01
SENSING_EE = (0.30, 0.35, 0.55)  # metres, base frame; the wrist camera sits here
SENSING_LOOK_AT = (0.65, 0.35, 0.0)  # where the sensing pose's camera points (the table's middle)
# 160x120 at perception stride 1 samples the scene as densely as the simulation's 320x240 at the default
# stride 2, and costs a quarter of the ray casting; counts and centroids are the same on these scenes.
CAMERA_SIZE = (160, 120)
PERCEPTION_STRIDE = 1
# VOSA updates its intents within this distance of the sensing pose (the authors' rule, about 0.15 m): nearer
# the objects the wrist camera sees them partially and the centroids drift.
SENSING_RADIUS_M = 0.15
DEFAULT_SCENES = 5
MAX_SCENES = 200
TREATMENTS = ("teleop", "sag", "vosa")


@dataclass(frozen=True)
class DemoAttempt:
    """One treatment on one scene.

    objects_true / objects_found: objects in the scene and in the goal set at the sensing pose (perceived
    for vosa, the oracle for sag, None for teleop). centroid_error_m: mean horizontal distance, metres,
    between each true object and its matched goal (None without goals). reached: within the tolerance before
    the time limit; time_s: seconds to reach (or the limit). input_magnitude: sum of ||u_h|| over 10 Hz
    ticks. mean_alpha: alpha averaged over the ticks. frozen_frames: VOSA frames perceived as too close.
    """

    treatment: str
    scene: int
    objects_true: int
    objects_found: int | None
    centroid_error_m: float | None
    reached: bool
    time_s: float
    input_magnitude: float
    mean_alpha: float
    frozen_frames: int = 0


class ScriptedUser:
    """A deterministic user at the Xbox 360 stick (SDL axes) who knows the true target.

    target: (3,) metres, base frame. speed_m_s: the arm's speed, to judge whether it moves by itself.
    trust_cos: the user lets go while the arm's velocity points within acos(trust_cos) of the target.
    reaction_ticks: ticks of own input before the user may let go. retry_ticks: after letting go and seeing
    the arm stop (no assistance, or the robot unsure), the user pushes this many ticks before letting go
    again. xy_tolerance_m: horizontal error under
    which the user switches to the z mode; back_to_xy: it switches back when the horizontal error exceeds
    this many times that (hysteresis: a user does not toggle modes on every centimetre of drift).
    """

    def __init__(
        self,
        target: np.ndarray,
        speed_m_s: float,
        trust_cos: float = 0.9,
        reaction_ticks: int = 3,
        retry_ticks: int = 30,
        xy_tolerance_m: float = 0.015,
        back_to_xy: float = 2.5,
    ) -> None:
        self.target = np.asarray(target, dtype=float)
        self.speed_m_s = speed_m_s
        self.trust_cos = trust_cos
        self.reaction_ticks = reaction_ticks
        self.retry_ticks = retry_ticks
        self._idle = False
        self.xy_tolerance_m = xy_tolerance_m
        self.back_to_xy = back_to_xy
        self._pushed = 0
        self._b_down = False

    def act(self, ee: np.ndarray, velocity: np.ndarray, mode_is_z: bool) -> JoystickState:
        """This tick's raw controller state given the arm's position and last velocity (m/s)."""
        from study.inputs.base import xbox_state

        error = self.target - ee
        distance = float(np.linalg.norm(error))
        speed = float(np.linalg.norm(velocity))
        moving = speed > 0.5 * self.speed_m_s and distance > 0
        if self._idle and not moving:
            # Let go and the arm stopped: it does not drive by itself here; push for a while before retrying.
            self._pushed = self.reaction_ticks - self.retry_ticks
        self._idle = False
        going_right = moving and float(velocity @ error) / (speed * distance) > self.trust_cos
        if going_right and self._pushed >= self.reaction_ticks:
            self._b_down = False
            self._idle = True
            return xbox_state()
        horizontal = float(np.hypot(error[0], error[1]))
        want_z = horizontal <= (self.back_to_xy * self.xy_tolerance_m if mode_is_z else self.xy_tolerance_m)
        if want_z != mode_is_z:
            # A switch costs a tick with the stick at rest, and B must be released before the next press.
            pressed = not self._b_down
            self._b_down = pressed
            return xbox_state(pressed={"B"} if pressed else set())
        self._b_down = False
        self._pushed += 1
        if mode_is_z:
            return xbox_state((0.0, -1.0 if error[2] > 0 else 1.0))
        # SDL: stick up (y -1) drives +x, stick left (x -1) drives +y (vosa.joystick's default layout).
        return xbox_state((-error[1] / horizontal, -error[0] / horizontal))


def _scene_targets(scene: TableScene) -> np.ndarray:
    """(n, 3) the objects' centres: footprint centre at half height, metres, base frame."""
    return np.array(
        [[o.center_xy[0], o.center_xy[1], scene.table_height + 0.5 * float(o.height)] for o in scene.objects]
    )


def in_grasp_zone(ee: np.ndarray, scene: TableScene, index: int) -> bool:
    """Whether the end effector (metres, base frame) is where a gripper could close on object ``index``."""
    obj = scene.objects[index]
    horizontal = math.hypot(ee[0] - obj.center_xy[0], ee[1] - obj.center_xy[1])
    low = scene.table_height + GRASP_MIN_HEIGHT_M
    high = max(low, scene.object_top(index) - GRASP_TOP_MARGIN_M)
    return horizontal <= REACH_TOLERANCE_M and low <= ee[2] <= high


def _match_error(truth: np.ndarray, goals: np.ndarray) -> float | None:
    """Mean horizontal distance (m) between true objects and goals, matched one to one (Hungarian)."""
    if len(goals) == 0:
        return None
    from scipy.optimize import linear_sum_assignment

    cost = np.linalg.norm(truth[:, None, :2] - goals[None, :, :2], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def run_attempt(treatment: str, scene: TableScene, target_index: int, scene_index: int, seed: int) -> DemoAttempt:
    """One treatment on one scene: the scripted user, the policy and a kinematic end effector at 10 Hz."""
    from vosa.assistance import AssistanceConfig, AssistanceInput, make_policy
    from vosa.camera import CameraIntrinsics
    from vosa.joystick import ControlMode, JoystickMapper
    from vosa.perception import PerceptionConfig
    from vosa.synthetic import look_at, render

    config = AssistanceConfig(sensing_radius_m=SENSING_RADIUS_M)
    truth = _scene_targets(scene)
    perception = PerceptionConfig(seed=seed, stride=PERCEPTION_STRIDE)
    policy = make_policy(treatment, config, oracle_goals=truth, has_placing=False, perception=perception)
    intrinsics = CameraIntrinsics.d435i_color(*CAMERA_SIZE)
    camera_pose = look_at(SENSING_EE, SENSING_LOOK_AT)
    frame_rng = np.random.default_rng([seed, scene_index])
    user = ScriptedUser(truth[target_index], config.speed_m_s)
    mapper = JoystickMapper()
    ee = np.array(SENSING_EE, dtype=float)
    velocity = np.zeros(3)
    dt = 1.0 / CONTROL_RATE_HZ
    found: int | None = None
    error: float | None = None
    if treatment == "sag":
        found, error = len(truth), _match_error(truth, truth)
    alphas: list[float] = []
    magnitude = 0.0
    frozen = 0
    reached = False
    ticks = round(TIME_LIMIT_S * CONTROL_RATE_HZ)
    t = 0.0
    for tick in range(ticks):
        t = tick * dt
        if in_grasp_zone(ee, scene, target_index):
            reached = True
            break
        human = mapper.map(user.act(ee, velocity, mapper.mode is ControlMode.Z))
        frame = None
        if policy.needs_frames and policy.wants_frame(t, ee):
            pose = camera_pose.copy()
            pose[:3, 3] = ee  # the wrist camera moves with the end effector, its orientation held
            frame = render(scene, intrinsics, pose, rng=frame_rng, time=t)
        out = policy.step(AssistanceInput(t, ee.copy(), False, False, human, frame))
        d = out.diagnostics
        if frame is not None and d.intent_set is not None:
            if found is None:  # the first frame, at the sensing pose
                found = len(d.intent_set.intents)
                error = _match_error(truth, d.intent_set.positions)
            frozen += d.intent_set.frozen
        alphas.append(d.alpha)
        magnitude += human.magnitude
        velocity = np.asarray(out.velocity, dtype=float)
        ee = ee + velocity * dt
    return DemoAttempt(
        treatment=treatment,
        scene=scene_index,
        objects_true=len(truth),
        objects_found=found,
        centroid_error_m=error,
        reached=reached,
        time_s=t if reached else TIME_LIMIT_S,
        input_magnitude=magnitude,
        mean_alpha=float(np.mean(alphas)) if alphas else 0.0,
        frozen_frames=frozen,
    )


def run_demo(n_scenes: int, seed: int) -> list[DemoAttempt]:
    """Every treatment on ``n_scenes`` random scenes drawn from ``seed``; the same scenes and targets for all."""
    from vosa.synthetic import random_scene

    rng = np.random.default_rng(seed)
    attempts = []
    for i in range(n_scenes):
        scene = random_scene(rng, int(rng.integers(2, 5)))
        target = int(rng.integers(len(scene.objects)))
        for treatment in TREATMENTS:
            attempts.append(run_attempt(treatment, scene, target, i, seed))
    return attempts


def summarise(attempts: list[DemoAttempt]) -> list[dict[str, str]]:
    """One row of display strings per treatment (the table ``demo`` prints)."""
    rows = []
    for treatment in TREATMENTS:
        mine = [a for a in attempts if a.treatment == treatment]
        if not mine:
            continue
        true = sum(a.objects_true for a in mine)
        counts = [a.objects_found for a in mine if a.objects_found is not None]
        found = exact = "-"
        if len(counts) == len(mine):
            found = f"{sum(counts)}/{true}"
            exact = f"{sum(a.objects_found == a.objects_true for a in mine)}/{len(mine)}"
        errors = [a.centroid_error_m for a in mine if a.centroid_error_m is not None]
        reached = [a for a in mine if a.reached]
        rows.append({
            "treatment": treatment,
            "objects found": found,
            "counted right": exact,
            "error (cm)": f"{100 * np.mean(errors):.1f}" if errors else "-",
            "reached": f"{len(reached)}/{len(mine)}",
            "time (s)": f"{np.mean([a.time_s for a in reached]):.1f}" if reached else "-",
            "input": f"{np.mean([a.input_magnitude for a in mine]):.1f}",
            "mean alpha": f"{np.mean([a.mean_alpha for a in mine]):.2f}",
        })  # fmt: skip
    return rows


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)


def demo(
    scenes: int = typer.Option(DEFAULT_SCENES, "--scenes", help=f"How many random scenes (1-{MAX_SCENES})."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed (>= 0): scenes, targets, depth noise, clustering."),
) -> None:
    """Perceive generated scenes and run Teleop, SAG and VOSA on them; print a summary per treatment."""
    if not 1 <= scenes <= MAX_SCENES:
        raise UserError(f"--scenes: expected a whole number from 1 to {MAX_SCENES}, got {scenes}")
    from rich.console import Console
    from rich.table import Table

    attempts = run_demo(scenes, seed)
    table = Table(
        title=f"VOSA demo: {scenes} generated scene(s), seed {seed}",
        caption=(
            f"Kinematic end effector at {CONTROL_RATE_HZ:g} Hz, 5 cm/s; scripted user; reached = within "
            f"{100 * REACH_TOLERANCE_M:g} cm of the target's axis, below its top, within {TIME_LIMIT_S:g} s. "
            "VOSA perceives "
            f"{CAMERA_SIZE[0]}x{CAMERA_SIZE[1]} frames at 2 Hz (geometric counter); SAG has the exact object list. "
            "Objects found: goals at the sensing pose / objects in the scenes; error: horizontal distance from "
            "each object to its matched goal. Time: mean over the attempts "
            "that reached. Input: the input magnitude, sum of ||u_h|| per 10 Hz tick, mean per attempt."
        ),
    )
    rows = summarise(attempts)
    for column in rows[0]:
        table.add_column(column, justify="left" if column == "treatment" else "right", no_wrap=column == "treatment")
    for row in rows:
        table.add_row(*row.values())
    Console().print(table)
