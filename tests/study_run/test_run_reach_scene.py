"""The kinematic world's reach-and-close task (``KinematicScene.reach_and_close``), the trial loop tests' scene."""

from __future__ import annotations

import numpy as np
import pytest

from study.worlds.base import GripperCommand, TaskState, WorldCommand
from study.worlds.kinematic import KinematicScene, KinematicWorld, ReachZone

START, TARGET = (0.5, 0.0, 0.2), (0.6, 0.0, 0.2)


def _drive(world: KinematicWorld, velocity: tuple[float, float, float], ticks: int) -> None:
    for _ in range(ticks):
        world.step(WorldCommand(np.array(velocity), GripperCommand.NONE))


def test_reach_and_close_succeeds_only_with_the_gripper_closed_inside_the_zone():
    scene = KinematicScene.reach_and_close(START, TARGET, 0.01)
    assert scene.objects == {} and scene.plan == [] and scene.camera is None
    assert scene.reach == ReachZone((0.6, 0.0), 0.01, pytest.approx(0.19), pytest.approx(0.21), closed=True)
    world = KinematicWorld(control_rate_hz=10.0)
    assert np.allclose(world.reset(scene).ee_position, START)
    world.step(WorldCommand(np.zeros(3), GripperCommand.CLOSE))
    assert world.status().state is TaskState.RUNNING  # closed, but 10 cm short of the target
    world.step(WorldCommand(np.zeros(3), GripperCommand.OPEN))
    _drive(world, (0.05, 0.0, 0.0), 20)  # 2 s at 5 cm/s: 0.1 m along +x
    assert np.allclose(world.ee, TARGET) and world.status().state is TaskState.RUNNING  # there, gripper open
    world.step(WorldCommand(np.zeros(3), GripperCommand.CLOSE))
    assert world.status().state is TaskState.SUCCESS


def test_a_zone_that_does_not_ask_for_the_gripper_succeeds_on_entry():
    scene = KinematicScene(objects={}, plan=[], home=np.array(START), reach=ReachZone((0.6, 0.0), 0.01, 0.19, 0.21))
    world = KinematicWorld(control_rate_hz=10.0, speed_limit_m_s=0.05)
    world.reset(scene)
    _drive(world, (0.5, 0.0, 0.0), 10)  # asked for 50 cm/s, capped at 5 cm/s: 5 cm in 1 s, still outside
    assert world.status().state is TaskState.RUNNING
    _drive(world, (0.5, 0.0, 0.0), 10)
    assert not world.closed and world.status().state is TaskState.SUCCESS
