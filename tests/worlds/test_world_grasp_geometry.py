"""The grasp check is geometric: an object holds only when it stands between the finger pads.

The gripper is level, pointing along +x, its fingers closing along y: an object enters between them from the
front. It must lie wholly between the pads along y (a finger landing on it holds nothing), the TCP's height
must be within the object's, and the pads must reach into it along x.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from study.scenes import load_scene, scene_path
from study.worlds import gen3
from study.worlds.base import GripperCommand, WorldCommand
from study.worlds.pybullet_world import GRASP_TOLERANCE_M, PyBulletWorld


@pytest.fixture(scope="module")
def world():
    w = PyBulletWorld(renderer="tiny")
    yield w
    w.close()


def _close_with_object_at(world: PyBulletWorld, scene_name: str, name: str, offset_along: float, yaw=0.0) -> bool:
    """Reset, put ``name`` with its centre ``offset_along`` m from the TCP along the closing axis (at the
    TCP's height, so the pads cover its side), close the gripper; whether it is then held."""
    scene = load_scene(scene_path(scene_name))
    obs = world.reset(scene, seed=0)
    r = np.array(p.getMatrixFromQuaternion(obs.ee_orientation.tolist())).reshape(3, 3)
    closing = r[:, 0]
    centre = obs.ee_position + offset_along * closing
    uid = world._bodies[name].uid
    orn = p.getQuaternionFromEuler([0.0, 0.0, yaw])
    p.resetBasePositionAndOrientation(uid, centre.tolist(), orn, physicsClientId=world.client)
    # The check runs at the start of the tick, before any physics step could push the object.
    world.step(WorldCommand(gripper=GripperCommand.CLOSE))
    return world.ground_truth().held == name


def _limit(half_width: float) -> float:
    """The largest centre offset (m) for which the object still lies between the open pads."""
    return gen3.GRIPPER_MAX_HALF_OPENING + GRASP_TOLERANCE_M - half_width


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_world_grasp_boundary_for_a_can(world, sign):
    radius = load_scene(scene_path("practice_teleop_grasp")).object("soup_can").size[0] / 2.0
    edge = _limit(radius)  # 1.15 cm for the 6.6 cm can in the 8.5 cm opening
    assert 0.005 < edge < 0.015
    assert _close_with_object_at(world, "practice_teleop_grasp", "soup_can", 0.0)
    assert _close_with_object_at(world, "practice_teleop_grasp", "soup_can", sign * (edge - 0.001))
    assert not _close_with_object_at(world, "practice_teleop_grasp", "soup_can", sign * (edge + 0.001))
    # The old check accepted a centre up to 3.85 cm off: a finger would have landed on the can.
    assert not _close_with_object_at(world, "practice_teleop_grasp", "soup_can", sign * 0.03)


def test_world_grasp_boundary_for_a_box_uses_its_half_width_along_the_fingers(world):
    box = load_scene(scene_path("deceptive_grasping")).object("decoy_box")
    half = box.size[0] / 2.0  # square footprint, yaw 0: half the side along the closing axis
    assert _close_with_object_at(world, "deceptive_grasping", "decoy_box", _limit(half) - 0.001)
    assert not _close_with_object_at(world, "deceptive_grasping", "decoy_box", _limit(half) + 0.001)
    # Turned 45 degrees, its footprint along the fingers is the half diagonal: the same offset no longer fits.
    assert not _close_with_object_at(world, "deceptive_grasping", "decoy_box", _limit(half) - 0.001, yaw=np.pi / 4)
    diagonal = half * np.sqrt(2.0)
    assert _close_with_object_at(world, "deceptive_grasping", "decoy_box", _limit(diagonal) - 0.001, yaw=np.pi / 4)


def _place(world: PyBulletWorld, name: str, centre: np.ndarray) -> None:
    uid = world._bodies[name].uid
    p.resetBasePositionAndOrientation(uid, centre.tolist(), [0, 0, 0, 1], physicsClientId=world.client)


def test_world_grasp_needs_the_pads_on_the_objects_side(world):
    scene = load_scene(scene_path("practice_teleop_grasp"))
    obs = world.reset(scene, seed=0)
    can = scene.object("soup_can")
    # Its top 1 cm below the pads' lower edge (the fingers are 2.2 cm tall): the pads would close above it.
    below = obs.ee_position - np.array([0.0, 0.0, gen3.GRIPPER_FINGER_WIDTH / 2 + 0.01 + can.height / 2.0])
    _place(world, "soup_can", below)
    world.step(WorldCommand(gripper=GripperCommand.CLOSE))
    assert world.ground_truth().held is None


def test_world_grasp_needs_the_object_entered_between_the_fingers_from_the_front(world):
    scene = load_scene(scene_path("practice_teleop_grasp"))
    radius = scene.object("soup_can").size[0] / 2.0
    tip = gen3.GRIPPER_BODY_SIZE[2] + gen3.GRIPPER_FINGER_LENGTH - gen3.GEN3_TCP_OFFSET  # 2 cm beyond the TCP
    for ahead, held in ((tip + radius + 0.005, False), (tip + radius - 0.01, True), (0.0, True)):
        obs = world.reset(scene, seed=0)
        r = np.array(p.getMatrixFromQuaternion(obs.ee_orientation.tolist())).reshape(3, 3)
        # Along the tool axis (base +x): in front of the fingertips, just reached by the pads, centred.
        _place(world, "soup_can", obs.ee_position + ahead * r[:, 2])
        world.step(WorldCommand(gripper=GripperCommand.CLOSE))
        assert (world.ground_truth().held == "soup_can") is held, ahead
