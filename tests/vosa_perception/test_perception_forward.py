"""perceive() from a forward (level) view: the authors' wrist camera at their sensing pose.

Their tool is held level and points along base +x; the camera on it looks along the tool axis about 0.145 m
above the table, so it sees the objects standing on the table from the front and side, the table top at a
grazing angle, and the room (or nothing: the sky) behind them. Frames are ray-cast (``vosa.synthetic``) with
D435i-like noise and dropouts.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from scipy import ndimage

from tests.vosa_perception.helpers import INTRINSICS
from vosa.counting import GeometricCounter
from vosa.perception import PerceptionConfig, above_table_cloud, perceive
from vosa.synthetic import Box, Cylinder, DepthModel, TableScene, level_pose, random_scene, render

# The camera of the authors' sensing pose (their reset joint angles through the Gen3's kinematics and their
# camera mount; tests/vosa_perception/test_perception_forward.py::test_authors_camera_pose checks it).
AUTHORS_EYE = (0.184, 0.435, 0.145)
FORWARD_POSES = {
    "authors": (AUTHORS_EYE, 0.0, 0.0),
    "right_turned_left": ((0.18, 0.30, 0.145), np.radians(10), 0.0),
    "higher_pitched_down": ((0.22, 0.40, 0.22), 0.0, np.radians(12)),
    "lower_turned_right": ((0.16, 0.50, 0.12), np.radians(-10), 0.0),
}
# A crop for the forward view: x beyond the objects' back faces but short of whatever stands behind them, y
# over the objects, z from just above the table.
FORWARD = PerceptionConfig(workspace_min=(0.30, 0.12, 0.005), workspace_max=(1.00, 0.75, 0.40))
NOISY = DepthModel(dropout_fraction=0.03)
AUTHORS_OFFSET = (0.025, -0.01, 0.0)


def pose_named(name: str) -> np.ndarray:
    eye, yaw, pitch = FORWARD_POSES[name]
    return level_pose(eye, yaw, pitch)


def visible_scene(rng: np.random.Generator, n: int, pose: np.ndarray, min_pixels: int = 1500) -> TableScene:
    """A random scene of ``n`` objects in front of the camera in which every object is visible: its pixels one
    connected piece, at least ``min_pixels`` of the 640x480 image (an object hidden behind another, or seen as
    a sliver past it, cannot be counted from this view)."""
    for _ in range(200):
        scene = random_scene(rng, n, region_x=(0.55, 0.90), region_y=(0.22, 0.62))
        seg = render(scene, INTRINSICS, pose, depth_model=DepthModel.ideal()).segmentation
        pieces = [ndimage.label(seg == i + 1, np.ones((3, 3)))[1] for i in range(n)]
        sizes = [int(np.count_nonzero(seg == i + 1)) for i in range(n)]
        if all(p == 1 for p in pieces) and min(sizes) >= min_pixels:
            return scene
    raise AssertionError("no visible scene found")


def object_centre(obj: Box | Cylinder) -> np.ndarray:
    """The object's centre: its footprint's centre at half its height (where the SAG goals lie)."""
    return np.array([obj.center_xy[0], obj.center_xy[1], obj.height / 2.0])


def test_authors_camera_pose() -> None:
    # The constant above is the camera of the authors' reset pose, level and looking along base +x.
    gen3 = pytest.importorskip("study.worlds.gen3")
    q = np.radians([287.87, 79.29, 152.622, 253.799, 281.052, 116.668, 90.08])
    camera = gen3.gen3_forward_kinematics(q, gen3.GEN3_CAMERA_MOUNT)
    assert camera[:3, 3] == pytest.approx(AUTHORS_EYE, abs=0.002)
    assert np.dot(camera[:3, 2], (1.0, 0.0, 0.0)) > 0.999
    assert np.abs(level_pose(AUTHORS_EYE)[:3, :3] - camera[:3, :3]).max() < 0.03


CASES = [(pose, n) for i, pose in enumerate(FORWARD_POSES) for n in range(1, 7) if (n + i) % 2 == 0 or n in (1, 6)]


@pytest.mark.parametrize(("pose_name", "n_objects"), CASES)
def test_counts_are_exact_from_the_front(pose_name: str, n_objects: int) -> None:
    pose = pose_named(pose_name)
    rng = np.random.default_rng(1000 + 7 * n_objects + len(pose_name))
    scene = visible_scene(rng, n_objects, pose)
    frame = render(scene, INTRINSICS, pose, depth_model=NOISY, rng=rng)
    result = perceive(frame, FORWARD, GeometricCounter())
    assert not result.frozen, result.reason
    assert result.count == n_objects
    # Every intent lies on an object: within its footprint circle (plus noise), on its camera-facing half.
    for intent in result.intents:
        d = [np.hypot(*(intent.position[:2] - o.center_xy)) - o.footprint_radius for o in scene.objects]
        assert min(d) < 0.005


@pytest.mark.parametrize("pose_name", ["authors", "right_turned_left"])
def test_counts_are_exact_at_the_simulations_resolution(pose_name: str) -> None:
    small = INTRINSICS.scaled(320, 240)
    pose = pose_named(pose_name)
    for n in (2, 4, 5):
        rng = np.random.default_rng(50 + n)
        scene = visible_scene(rng, n, pose)
        frame = render(scene, small, pose, depth_model=NOISY, rng=rng)
        assert perceive(frame, FORWARD, GeometricCounter()).count == n


def test_grazing_faces_do_not_become_objects() -> None:
    # A box behind and to the side: from a level camera its side face is seen nearly edge-on, its samples
    # centimetres apart along the line of sight. Kept, they form thin columns on the footprint grid, each
    # tall enough to count as one more object; the depth-step filter drops all but the nearest.
    scene = TableScene(objects=(Cylinder((0.613, 0.482), 0.033, 0.12), Cylinder((0.613, 0.258), 0.033, 0.12),
                                Box((0.70, 0.37), (0.06, 0.06, 0.15))))
    frame = render(scene, INTRINSICS, level_pose(AUTHORS_EYE), depth_model=NOISY)
    assert perceive(frame, FORWARD, GeometricCounter()).count == 3
    unfiltered = dataclasses.replace(FORWARD, max_depth_step_m=float("inf"))
    assert perceive(frame, unfiltered, GeometricCounter()).count > 3
    assert above_table_cloud(frame, FORWARD).edge_fraction > 0


def test_deceptive_layout_counts_three() -> None:
    # The study's deceptive grasping: a bottle and a juice box side by side at x 0.613, y 0.258 and 0.482, and
    # the (shorter) target can behind and between them, seen through the gap.
    bottle = Cylinder((0.613, 0.258), 0.035, 0.232)
    juice = Box((0.613, 0.482), (0.06, 0.06, 0.142))
    target = Cylinder((0.72, 0.37), 0.033, 0.10)
    scene = TableScene(objects=(bottle, juice, target))
    config = dataclasses.replace(FORWARD, intent_offset_m=AUTHORS_OFFSET)
    for seed in range(3):
        frame = render(scene, INTRINSICS, level_pose(AUTHORS_EYE), depth_model=NOISY,
                       rng=np.random.default_rng(seed))
        result = perceive(frame, config, GeometricCounter())
        assert not result.frozen and result.count == 3
        found = result.positions
        for obj in (bottle, juice, target):
            assert np.linalg.norm(found - object_centre(obj), axis=1).min() < 0.04
        # The target's intent is the one behind the decoys.
        back = found[np.argmax(found[:, 0])]
        assert back[:2] == pytest.approx(target.center_xy, abs=0.02)


def test_what_stands_behind_the_objects_is_cropped_away() -> None:
    # A shelf (a cabinet 0.30 m high) behind the objects, its front at x 1.04: beyond the crop's x it is no
    # intent; a crop reaching past it makes it one or more (the objects in front split its visible face).
    objects = (Cylinder((0.63, 0.31), 0.033, 0.12), Cylinder((0.61, 0.49), 0.035, 0.22))
    shelf = Box((1.12, 0.40), (0.16, 0.50, 0.30))
    frame = render(TableScene(objects=(*objects, shelf), table_x=(-0.3, 1.3)), INTRINSICS, level_pose(AUTHORS_EYE),
                   depth_model=NOISY)
    assert perceive(frame, FORWARD, GeometricCounter()).count == 2
    deep = dataclasses.replace(FORWARD, workspace_max=(1.30, 0.75, 0.40))
    wide = perceive(frame, deep, GeometricCounter())
    assert wide.count >= 3 and wide.positions[:, 0].max() > 1.0


def test_a_wall_within_range_behind_the_table_is_removed() -> None:
    # The room's far wall 1.5 m in front of the camera, read as valid depth: beyond the crop, so never an object.
    objects = (Cylinder((0.63, 0.31), 0.033, 0.12),)
    frame = render(TableScene(objects=objects, wall_x=1.7), INTRINSICS, level_pose(AUTHORS_EYE), depth_model=NOISY)
    assert np.mean(frame.depth > 1.4) > 0.3
    result = perceive(frame, FORWARD, GeometricCounter())
    assert not result.frozen and result.count == 1


def test_sky_reading_zero_does_not_freeze() -> None:
    # No room: the half of the image above the table sees nothing and reads 0. A 0 there is "nothing in range",
    # not "too close": the table and the objects below the horizon are seen, and the set updates.
    objects = (Cylinder((0.627, 0.314), 0.033, 0.12), Cylinder((0.606, 0.488), 0.035, 0.22))
    frame = render(TableScene(objects=objects, wall_x=None, floor_height=-50.0), INTRINSICS,
                   level_pose(AUTHORS_EYE), depth_model=NOISY)
    assert np.mean(frame.depth == 0) > 0.5, "test scene: most of the image must read 0"
    result = perceive(frame, FORWARD, GeometricCounter())
    assert not result.frozen, result.reason
    assert result.count == 2


def test_dark_patch_above_the_table_does_not_freeze_but_one_on_it_does() -> None:
    # A real D435i reads 0 on dark or far surfaces too. An enclosed 0 region on the wall behind (a black
    # monitor) is not in front of the table: no freeze. The same region where the camera looks at the table
    # is an object it cannot see (too close, or black): freeze.
    objects = (Cylinder((0.63, 0.31), 0.033, 0.12),)
    frame = render(TableScene(objects=objects, wall_x=2.0), INTRINSICS, level_pose(AUTHORS_EYE),
                   depth_model=DepthModel(dropout_fraction=0.0))
    on_wall = frame.depth.copy()
    on_wall[60:180, 250:420] = 0.0
    result = perceive(dataclasses.replace(frame, depth=on_wall), FORWARD, GeometricCounter())
    assert not result.frozen, result.reason
    assert result.count == 1
    on_table = frame.depth.copy()
    on_table[330:420, 40:160] = 0.0
    blind = perceive(dataclasses.replace(frame, depth=on_table), FORWARD, GeometricCounter())
    assert blind.frozen and "region" in blind.reason


def test_approaching_an_object_until_it_fills_the_view_freezes() -> None:
    # The gripper drives toward a box; the camera, level, ends up 0.20 m from its front face, which fills the
    # lower image and reads 0 (under the 0.28 m minimum range).
    box = Box((0.55, 0.40), (0.10, 0.30, 0.25))
    scene = TableScene(objects=(box,))
    far = perceive(render(scene, INTRINSICS, level_pose((0.10, 0.40, 0.12))), FORWARD, GeometricCounter())
    assert not far.frozen and far.count == 1
    eye_near = (0.30, 0.40, 0.12)
    near = render(scene, INTRINSICS, level_pose(eye_near))
    # Unknown before: the pixels that should see the table read 0.
    blind = perceive(near, FORWARD, GeometricCounter())
    assert blind.frozen and "pixels facing the table" in blind.reason and blind.intents == ()
    # Known before: its front face is inside the minimum range; the set is carried over.
    kept = perceive(near, FORWARD, GeometricCounter(), previous=far)
    assert kept.frozen and re.search(r"known object is 0\.(19|20)\d m away", kept.reason), kept.reason
    assert np.array_equal(kept.positions, far.positions)


def test_camera_looking_away_from_the_table_freezes() -> None:
    frame = render(TableScene(objects=(Cylinder((0.63, 0.31), 0.033, 0.12),)), INTRINSICS,
                   level_pose(AUTHORS_EYE, pitch_down=-np.radians(40)))
    result = perceive(frame, FORWARD, GeometricCounter())
    assert result.frozen and "looks away" in result.reason


def test_the_offset_moves_every_intent_and_nothing_else() -> None:
    scene = random_scene(np.random.default_rng(3), 3, region_x=(0.55, 0.85), region_y=(0.25, 0.6))
    frame = render(scene, INTRINSICS, level_pose(AUTHORS_EYE), depth_model=NOISY)
    plain = perceive(frame, FORWARD, GeometricCounter())
    moved = perceive(frame, dataclasses.replace(FORWARD, intent_offset_m=AUTHORS_OFFSET), GeometricCounter())
    assert moved.count == plain.count and plain.count > 0
    assert np.allclose(moved.positions - plain.positions, AUTHORS_OFFSET)
    for a, b in zip(plain.intents, moved.intents, strict=True):
        assert np.array_equal(a.lower, b.lower) and np.array_equal(a.extent, b.extent)
        assert a.top_height == b.top_height and a.point_count == b.point_count


def test_the_authors_offset_brings_front_face_centroids_to_the_objects_centres() -> None:
    # From the front, a centroid lies on the visible faces: short of the centre in x by about half the object's
    # depth. The authors' +0.025 m x offset makes up most of it, over many objects and poses.
    offset_config = dataclasses.replace(FORWARD, intent_offset_m=AUTHORS_OFFSET)
    plain_err, offset_err = [], []
    for i, pose_name in enumerate(FORWARD_POSES):
        pose = pose_named(pose_name)
        for n in (1, 2, 3):
            rng = np.random.default_rng(300 + 10 * i + n)
            # The study's objects: cans and bottles 6-7 cm across.
            scene = visible_scene(rng, n, pose)
            scene = dataclasses.replace(scene, objects=tuple(
                Cylinder(o.center_xy, float(rng.uniform(0.03, 0.036)), o.height, o.color) for o in scene.objects))
            frame = render(scene, INTRINSICS, pose, depth_model=NOISY, rng=rng)
            centres = np.array([object_centre(o) for o in scene.objects])
            for config, errors in ((FORWARD, plain_err), (offset_config, offset_err)):
                found = perceive(frame, config, GeometricCounter()).positions
                assert len(found) == n
                nearest = np.argmin(np.linalg.norm(found[:, None, :2] - centres[None, :, :2], axis=2), axis=0)
                errors.extend(found[nearest] - centres)
    plain, offset = np.array(plain_err), np.array(offset_err)
    # Without it the intents lie 2-3 cm short in x; with it within a centimetre on average, and nearer overall.
    assert -0.03 < plain[:, 0].mean() < -0.02
    assert abs(offset[:, 0].mean()) < 0.005
    assert np.linalg.norm(offset, axis=1).mean() < 0.6 * np.linalg.norm(plain, axis=1).mean()


def test_a_bad_offset_is_refused() -> None:
    with pytest.raises(ValueError, match="intent_offset_m"):
        PerceptionConfig(intent_offset_m=(0.025, -0.01))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="intent_offset_m"):
        PerceptionConfig(intent_offset_m=(0.0, float("nan"), 0.0))


def test_an_intents_box_holds_its_visible_faces() -> None:
    # From the front the box of a box's points spans its front face in y and z, and only a sliver in x (the
    # side face seen edge-on is dropped); the freeze rule measures the camera's distance to this box.
    box = Box((0.70, 0.40), (0.06, 0.10, 0.12))
    frame = render(TableScene(objects=(box,)), INTRINSICS, level_pose((0.20, 0.40, 0.145)),
                   depth_model=DepthModel.ideal())
    (intent,) = perceive(frame, FORWARD, GeometricCounter()).intents
    upper = intent.lower + intent.extent
    assert intent.lower[0] == pytest.approx(0.67, abs=0.002) and upper[0] < 0.68
    assert intent.lower[1] == pytest.approx(0.35, abs=0.005) and upper[1] == pytest.approx(0.45, abs=0.005)
    assert intent.lower[2] < 0.02 and upper[2] == pytest.approx(0.12, abs=0.003) == intent.top_height
