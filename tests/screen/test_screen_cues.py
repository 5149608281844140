"""The drop line: where it lands (a ray test in the simulation) and where it falls in a picture."""

from __future__ import annotations

import numpy as np
import pytest

from study.scenes import load_scene, scene_path
from study.screen.cues import DASH_PITCH_M, drop_cue, drop_line_pixels
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_render import look_at
from vosa.camera import CameraIntrinsics

pytestmark = pytest.mark.slow
CAN = (0.644, 0.351)  # practice_teleop_grasp's can: 6.6 cm wide, 15 cm tall, on the table (z = 0)


@pytest.fixture(scope="module")
def world():
    with PyBulletWorld() as w:
        w.reset(load_scene(scene_path("practice_teleop_grasp")))
        yield w


@pytest.mark.parametrize(
    ("top", "landing"),
    [
        ((0.28, 0.40, 0.086), 0.0),  # the sensing pose: between the gripper's fingers, down to the table
        ((*CAN, 0.20), 0.15),  # over the can: on its top
        ((*CAN, 0.07), 0.0),  # in the can (the fingers around it): the table under it
        ((CAN[0] - 0.033, CAN[1], 0.086), 0.0),  # on the can's front face: the table
    ],
)
def test_the_line_lands_on_the_nearest_surface_below_not_on_the_robot_or_what_it_starts_in(world, top, landing):
    cue = drop_cue(world.client, np.array(top), world.robot)
    assert cue[:3] == pytest.approx(top, abs=1e-6)
    assert cue[3] == pytest.approx(landing, abs=1e-3)


def test_nothing_below_leaves_the_line_undrawn(world):
    cue = drop_cue(world.client, np.array([0.3, 0.4, -5.0]), world.robot)  # under the floor
    assert cue[3] == pytest.approx(-5.0)
    pose = look_at(np.array([0.3, -1.0, 0.1]), np.array([0.3, 0.4, 0.1]))
    intr = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0)
    assert drop_line_pixels(pose, intr, cue).dashes == ()


def test_a_dash_and_a_gap_every_2_cm_from_the_surface_up_and_a_spot_where_it_lands():
    pose = look_at(np.array([0.6, -1.0, 0.1]), np.array([0.6, 0.3, 0.1]))  # from the side: up is up
    intr = CameraIntrinsics(640, 480, 600.0, 600.0, 320.0, 240.0)
    line = drop_line_pixels(pose, intr, np.array([0.6, 0.3, 0.1, 0.0]))
    assert len(line.dashes) == round(0.1 / DASH_PITCH_M)
    bottoms = [start[1] for start, _ in line.dashes]
    assert bottoms == sorted(bottoms, reverse=True)  # from the surface up: image rows decrease
    assert all(end[1] < start[1] for start, end in line.dashes)
    spot = np.array(line.spot)
    assert spot[:, 1].mean() == pytest.approx(bottoms[0], abs=8.0)  # the spot at the line's foot
    assert drop_line_pixels(pose, intr, np.full(4, np.nan)).spot == ()
    just_above = drop_line_pixels(pose, intr, np.array([0.6, 0.3, 0.005, 0.0]))  # 5 mm: less than a dash
    assert just_above.dashes == () and len(just_above.spot) > 3
