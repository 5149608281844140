"""The task as a participant was told it: the plan of sub-goals, and the objects as it sees them.

``plan_from_scene`` turns a scene's ``targets`` into ``SubGoal``s (which object, then which placement, with what
a person sees of the object's size); ``object_positions`` reads a world's ground truth (the person's eyes on the
table) into name -> position.

Units: metres; positions in the robot's base frame (x forward, y left, z up).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from study.scenes import Scene
from study.worlds.task_judge import GroundTruth


@dataclass(frozen=True, eq=False)
class SubGoal:
    """One step of the task as the participant was told it.

    object_name: the object to grasp (a key of the ground truth's object positions).
    place_at: (3,) m, base frame, where the object's reference point (the ground truth's position of it)
    should be when it is released; None for a grasp-and-lift step (deceptive grasping).
    grasp_offset: (3,) m, where the tool centre point should be relative to the object's reference point
    to have the fingers around it (default: at it).
    lift_m: m, how far it lifts the object after closing (before carrying, or as the end of a
    grasp-and-lift step: the task's own lift criterion plus a margin).
    place_radius_m: m, how far from ``place_at`` (horizontally) the object may stand and still be on its
    placement (what a person sees of the pedestal or slot).
    half_width_m: m, half the object's narrower horizontal extent (what a person sees of its size): with the
    open gripper's pad gap, the room either side of it between the pads; 0 when unknown.
    half_height_m: m, half the object's height: how far the pads' centre line may be from its middle and still
    cross it (it settles for part of that while fighting the robot); 0 when unknown (its own tolerance only).
    """

    object_name: str
    place_at: np.ndarray | None = None
    grasp_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lift_m: float = 0.08
    place_radius_m: float = 0.03
    half_width_m: float = 0.0
    half_height_m: float = 0.0


# What the operator accepts as the world's truth: the simulator's, or a test world's name -> position (3,) m.
ObjectTruth = GroundTruth | Mapping[str, npt.ArrayLike | None]


def object_positions(ground_truth: ObjectTruth | None) -> dict[str, np.ndarray]:
    """Object name -> (3,) position, metres, base frame, from a world's privileged ground truth.

    Accepts the simulator's ``GroundTruth`` or a plain mapping name -> position (a test world's); None (a world
    without ground truth) gives none. Objects not on the table yet (a roommate's later drinks) are absent.
    """
    if ground_truth is None:
        return {}
    positions = ground_truth.positions(present_only=True) if isinstance(ground_truth, GroundTruth) else ground_truth
    return {str(name): _position(pos) for name, pos in positions.items() if pos is not None}


def _position(pos: npt.ArrayLike) -> np.ndarray:
    # The simulator's positions are (3,) float64 already (read every tick): used as they are, as asarray would.
    if isinstance(pos, np.ndarray) and pos.shape == (3,) and pos.dtype == np.float64:
        return pos
    return np.asarray(pos, dtype=float).reshape(3)


def plan_from_scene(scene: Scene, lift_margin_m: float = 0.03) -> list[SubGoal]:
    """The sub-goals a participant is told for ``scene`` (a ``study.scenes.Scene``), in its ``targets`` order.

    Object positions are the world's ground truth, the object's centre (``PyBulletWorld.ground_truth``), so
    the grasp offset is the scene's grasp height above the object's bottom minus half its height, and an
    object is placed when its centre rests on the placement's fixture top (plus half its height) at the
    placement's x-y. A grasp-and-lift task lifts ``lift_margin_m`` beyond the success rule's lift.
    """
    rule_lift = scene.success.lift_m
    plan: list[SubGoal] = []
    for target in scene.targets:
        obj = scene.object(target.object)
        offset = np.array([0.0, 0.0, float(obj.grasp_height) - obj.height / 2.0])
        place_at = None
        lift = 0.08
        radius = 0.03
        if target.placement:
            placement = scene.placement(target.placement)
            surface = float(scene.placement_surface(placement))
            place_at = np.array([placement.position[0], placement.position[1], surface + obj.height / 2.0])
            radius = float(placement.radius)
        else:
            lift = rule_lift + lift_margin_m
        half_width = float(min(obj.size[0], obj.size[1])) / 2.0
        plan.append(SubGoal(obj.name, place_at, offset, lift, radius, half_width, obj.height / 2.0))
    return plan

