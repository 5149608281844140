"""One gripper geometry (study.worlds.gripper): the simulated arm, the worlds and the simulated participant read it."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np

from study.simulated import SimulatedOperator, draw_params, recovery
from study.worlds import gen3
from study.worlds.gripper import GEN3_GRIPPER
from study.worlds.kinematic import KinematicWorld
from study.worlds.pybullet_world import GRASP_MIN_OVERLAP_M, GRASP_TOLERANCE_M, PyBulletWorld


def test_the_arm_and_the_worlds_are_built_from_the_one_gripper() -> None:
    g = GEN3_GRIPPER
    assert PyBulletWorld.gripper is g and KinematicWorld().gripper is g
    assert gen3.GRIPPER_MAX_HALF_OPENING == g.opening_m / 2.0 == 0.0425
    assert g.tcp_offset_m == gen3.GEN3_TCP_OFFSET
    assert (g.grasp_tolerance_m, g.grasp_min_overlap_m) == (GRASP_TOLERANCE_M, GRASP_MIN_OVERLAP_M)
    urdf = gen3.gen3_urdf()
    # The fingers' boxes and their stroke in the simulated arm's URDF are the gripper's.
    assert f'<box size="{g.finger_thickness_m} {g.finger_width_m} {g.finger_length_m}"/>' in urdf
    assert f'upper="{g.half_opening_m}"' in urdf
    near, far = g.pad_span_m
    assert np.isclose(near, -0.02) and np.isclose(far - near, g.finger_length_m)


def test_the_operator_must_be_given_the_gripper() -> None:
    assert inspect.signature(SimulatedOperator).parameters["gripper"].default is inspect.Parameter.empty
    op = SimulatedOperator(draw_params(0, "P01"), 1, GEN3_GRIPPER)
    assert op.gripper is GEN3_GRIPPER


def test_a_wider_gripper_changes_what_the_operator_keeps_off() -> None:
    # A neighbour 10.5 cm beside the tool, level with the fingers: the 2F-85's outer faces (5.45 cm out) leave
    # it 1.05 cm, more than the 8 mm it keeps off; fingers 1 cm thicker leave 0.05 cm, so it moves away (-y).
    ee = np.array([0.50, 0.30, 0.05])
    objects = {"target": np.array([0.60, 0.30, 0.05]), "neighbour": np.array([0.52, 0.405, 0.06])}
    assert recovery.keep_off(objects, ee, "target", GEN3_GRIPPER, 0.0) is None
    thick = dataclasses.replace(GEN3_GRIPPER, name="thicker fingers", finger_thickness_m=0.022)
    assert recovery.keep_off(objects, ee, "target", thick, 0.0) == -1.0
