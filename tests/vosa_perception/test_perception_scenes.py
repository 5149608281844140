"""The shipped scenes' ``[perception]`` crops, from the authors' forward view.

Every scene's objects (wherever the roommate puts them) must lie inside its crop, and every fixture (pedestals,
the shelf) outside it: the counter counts whatever rises above the table inside the box. Then ray-cast frames of
each scene's objects and fixtures, seen from the camera of its sensing pose, count exactly its objects.
"""

from __future__ import annotations

import numpy as np
import pytest

from study.scenes import available_scenes, load_scene, scene_path, scene_perception_config
from study.worlds import gen3
from tests.support.synthetic_scene import synthetic_scene
from vosa.camera import CameraIntrinsics
from vosa.counting import GeometricCounter
from vosa.perception import perceive
from vosa.synthetic import DepthModel, render

AUTHORS_OFFSET = (0.025, -0.01, 0.0)


def _footprint(size: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    half = np.asarray(size[:2], dtype=float) / 2
    return np.asarray(position[:2], dtype=float) - half, np.asarray(position[:2], dtype=float) + half


def _object_positions(scene: object) -> list[tuple[object, np.ndarray]]:
    """Every place an object stands during the task: its start and the roommate's deliveries and moves."""
    places = [(o, np.asarray(o.position, dtype=float)) for o in scene.objects]
    by_name = {o.name: o for o in scene.objects}
    for event in scene.roommate:
        places.append((by_name[event.object], np.asarray(event.position, dtype=float)))
    return places


@pytest.mark.parametrize("name", available_scenes())
def test_the_crop_holds_every_object_and_no_fixture(name: str) -> None:
    scene = load_scene(scene_path(name))
    lo, hi = scene.perception_crop_min, scene.perception_crop_max
    for obj, xy in _object_positions(scene):
        a, b = _footprint(obj.size, xy)
        # The whole footprint inside in y; in x the front face and the centre (the visible half) inside.
        assert lo[1] <= a[1] and b[1] <= hi[1], (name, obj.name, "y")
        assert lo[0] <= a[0] and xy[0] <= hi[0], (name, obj.name, "x")
        assert obj.size[2] + scene.table.height <= hi[2], (name, obj.name, "z")
    for fixture in scene.fixtures:
        a, b = _footprint(fixture.size, fixture.position)
        apart = b[0] < lo[0] or a[0] > hi[0] or b[1] < lo[1] or a[1] > hi[1]
        assert apart or fixture.top_height(scene.table.height) < lo[2], (name, fixture.name)


@pytest.mark.parametrize("name", available_scenes())
def test_the_sensing_pose_counts_exactly_the_scenes_objects(name: str) -> None:
    scene = load_scene(scene_path(name))
    pose = gen3.gen3_forward_kinematics(scene.sensing_joints, gen3.GEN3_CAMERA_MOUNT)
    # The camera looks forward, level: the authors' sensing pose.
    assert pose[:3, 2] @ (1.0, 0.0, 0.0) > 0.99
    synthetic, centres = synthetic_scene(scene, with_fixtures=True, wall_x=1.9)
    config = scene_perception_config(scene)
    for width, height in ((320, 240), (640, 480)):
        frame = render(synthetic, CameraIntrinsics.d435i_color(width, height), pose,
                       depth_model=DepthModel(dropout_fraction=0.02), rng=np.random.default_rng(width))
        result = perceive(frame, config, GeometricCounter())
        assert not result.frozen, (name, result.reason)
        assert result.count == len(centres), (name, width)
        # Front-face centroids: each object has an intent within 4 cm of its centre.
        d = np.linalg.norm(result.positions[None, :, :] - centres[:, None, :], axis=2)
        assert d.min(axis=1).max() < 0.04, (name, width)
