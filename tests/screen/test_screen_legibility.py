"""The participant's window shows the gripper's offset along every axis: one picture cannot (a move along
one axis is imitated by the other two), the default main view with the drop line's spot and the view from
above can, at every object of the paper's tasks (``study.screen.legibility``; projections, no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from study.protocol import Viewer
from study.scenes import load_scene, scene_path
from study.screen.hud import inset_size, view_size
from study.screen.legibility import Picture, axis_angle_deg, separable_px_per_cm
from study.screen.view import inset_camera, viewer_camera
from study.worlds.sim_render import look_at
from vosa.camera import CameraIntrinsics

SCENES = ("practice_teleop_grasp", "pick_and_place", "deceptive_grasping", "shelving")
POINTS = [np.array([*o.position[:2], o.size[2] / 2.0]) for name in SCENES for o in load_scene(scene_path(name)).objects]


def _pictures(viewer: Viewer) -> tuple[Picture, Picture, Picture]:
    main = Picture(*viewer_camera(viewer, *view_size(viewer.width, viewer.height, True)))
    spot = Picture(main.pose, main.intrinsics, (1.0, 1.0, 0.0))
    return main, spot, Picture(*inset_camera(viewer.inset, *inset_size(viewer.width, viewer.height)))


def test_an_orthographic_look_along_x_reads_y_and_z_exactly_and_x_not_at_all():
    # Far away with a long lens: nearly orthographic, so the figures are the lens's pixels per cm.
    intr = CameraIntrinsics(640, 480, 4000.0, 4000.0, 320.0, 240.0)
    pose = look_at(np.array([-40.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0]))
    resolution = separable_px_per_cm([Picture(pose, intr)], np.zeros(3))
    assert resolution[0] == pytest.approx(0.0, abs=1e-6)
    assert resolution[1:] == pytest.approx([1.0, 1.0], rel=0.01)  # 4000 px / 40 m = 1 px per cm


@pytest.mark.parametrize("point", POINTS, ids=lambda p: f"{p[0]:.2f},{p[1]:.2f}")
def test_the_default_window_reads_every_axis_at_every_object_and_the_main_view_alone_none(point):
    main, spot, top = _pictures(Viewer())
    assert separable_px_per_cm([main], point) == pytest.approx(np.zeros(3), abs=1e-6)
    with_spot = separable_px_per_cm([main, spot], point)
    default = separable_px_per_cm([main, spot, top], point)
    assert np.all(with_spot >= 2.0), with_spot  # pixels of a 960 x 640 window per cm
    assert np.all(default >= 2.2) and np.all(default >= with_spot), default
    # Behind the arm, forward and up point nearly the same way up the screen: why the window needs the cues.
    assert axis_angle_deg(main, point, 0, 2) < 40.0
