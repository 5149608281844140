"""``vosa-study demo``: the VOSA method end to end on generated scenes, without a simulator.

For each of N random tabletop scenes (``vosa.synthetic``: 2-4 boxes and cylinders, ray-cast RGB-D at 320x240
with D435i-like depth noise and dropouts), one object is the user's target. Under each treatment the scripted
user (``study.simulated.scripted.ScriptedUser``) drives the kinematic world's end effector
(``study.worlds.kinematic``) from the sensing pose to the target through the study's trial loop
(``study.trial.run_attempt``: the real joystick mapping, ``vosa.joystick``, and the real policy,
``vosa.assistance``); the end effector integrates the commanded velocity at 10 Hz (this is not the PyBullet
world: no arm, no contact, no grasp). VOSA perceives at 2 Hz from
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

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import typer

from study.errors import UserError

if TYPE_CHECKING:
    from study.worlds.kinematic import ReachZone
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
    ticks. mean_alpha: alpha averaged over the ticks.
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


def _scene_targets(scene: TableScene) -> np.ndarray:
    """(n, 3) the objects' centres: footprint centre at half height, metres, base frame."""
    return np.array(
        [[o.center_xy[0], o.center_xy[1], scene.table_height + 0.5 * float(o.height)] for o in scene.objects]
    )


def grasp_zone(scene: TableScene, index: int) -> ReachZone:
    """Where a gripper could close on object ``index``: within REACH_TOLERANCE_M of its vertical axis, from
    GRASP_MIN_HEIGHT_M above the table to GRASP_TOP_MARGIN_M under its top (metres, base frame)."""
    from study.worlds.kinematic import ReachZone

    obj = scene.objects[index]
    low = scene.table_height + GRASP_MIN_HEIGHT_M
    high = max(low, scene.object_top(index) - GRASP_TOP_MARGIN_M)
    return ReachZone((float(obj.center_xy[0]), float(obj.center_xy[1])), REACH_TOLERANCE_M, low, high)


def in_grasp_zone(ee: np.ndarray, scene: TableScene, index: int) -> bool:
    """Whether the end effector (metres, base frame) is where a gripper could close on object ``index``."""
    return grasp_zone(scene, index).contains(ee)


def _match_error(truth: np.ndarray, goals: np.ndarray) -> float | None:
    """Mean horizontal distance (m) between true objects and goals, matched one to one (Hungarian)."""
    if len(goals) == 0:
        return None
    from scipy.optimize import linear_sum_assignment

    cost = np.linalg.norm(truth[:, None, :2] - goals[None, :, :2], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def run_attempt(treatment: str, scene: TableScene, target_index: int, scene_index: int, seed: int) -> DemoAttempt:
    """One treatment on one scene: the scripted user and the policy through the study's trial loop
    (``study.trial.run_attempt``), on the kinematic world at 10 Hz with a wrist camera."""
    from study.simulated.scripted import ScriptedUser
    from study.trial import run_attempt as run_trial
    from study.worlds.kinematic import KinematicScene, KinematicWorld, WristCamera
    from vosa.assistance import AssistanceConfig, make_policy
    from vosa.camera import CameraIntrinsics
    from vosa.intents import IntentSet
    from vosa.perception import PerceptionConfig
    from vosa.synthetic import look_at

    config = AssistanceConfig(sensing_radius_m=SENSING_RADIUS_M)
    truth = _scene_targets(scene)
    perception = PerceptionConfig(seed=seed, stride=PERCEPTION_STRIDE)
    policy = make_policy(treatment, config, oracle_goals=truth, has_placing=False, perception=perception)
    camera = WristCamera(scene, CameraIntrinsics.d435i_color(*CAMERA_SIZE), look_at(SENSING_EE, SENSING_LOOK_AT))
    world_scene = KinematicScene(objects={f"object {i}": p for i, p in enumerate(truth)}, plan=[],
                                 home=np.array(SENSING_EE, dtype=float), reach=grasp_zone(scene, target_index),
                                 camera=camera)  # fmt: skip
    found: int | None = None
    error: float | None = None
    if treatment == "sag":
        found, error = len(truth), _match_error(truth, truth)
    perceived: list[IntentSet] = []
    alphas: list[float] = []
    # The trial loop hands the scene to the world untouched; the kinematic world's scene is its own kind.
    world_scene_any: Any = world_scene
    with ScriptedUser(truth[target_index], config.speed_m_s) as user:
        result = run_trial(KinematicWorld(CONTROL_RATE_HZ, config.speed_m_s), user, policy, world_scene_any,
                           control_rate_hz=CONTROL_RATE_HZ, perception_rate_hz=config.perception_rate_hz,
                           time_limit_s=TIME_LIMIT_S, on_sample=lambda row: alphas.append(row["alpha"]),
                           on_intents=lambda t, intents: perceived.append(intents),
                           seed=seed * MAX_SCENES + scene_index)  # fmt: skip
    if perceived and found is None:  # the first perception, at the sensing pose
        found, error = len(perceived[0].intents), _match_error(truth, perceived[0].positions)
    return DemoAttempt(
        treatment=treatment,
        scene=scene_index,
        objects_true=len(truth),
        objects_found=found,
        centroid_error_m=error,
        reached=result.success,
        time_s=result.completion_time_s if result.success else TIME_LIMIT_S,
        input_magnitude=result.input_magnitude,
        mean_alpha=float(np.mean(alphas)) if alphas else 0.0,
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
