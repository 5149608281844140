"""The ray-cast RGB-D renderer, look_at, random scenes and the camera maths."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.vosa_perception.helpers import INTRINSICS
from vosa.camera import CameraIntrinsics, invert_transform, transform_points
from vosa.perception import back_project, project
from vosa.synthetic import (
    BACKGROUND_ID,
    OBJECT_PALETTE,
    TABLE_ID,
    Box,
    Cylinder,
    DepthModel,
    TableScene,
    look_at,
    object_points,
    random_scene,
    render,
)

SMALL = CameraIntrinsics.d435i_color(320, 240)


def straight_down(x: float, y: float, height: float) -> np.ndarray:
    return look_at((x, y, height), (x, y, 0.0))


def test_table_seen_straight_down_has_exact_depth() -> None:
    frame = render(TableScene(), SMALL, straight_down(0.6, 0.3, 0.5), depth_model=DepthModel.ideal())
    assert frame.depth.dtype == np.float32 and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (240, 320) and frame.rgb.shape == (240, 320, 3)
    assert np.allclose(frame.depth, 0.5, atol=1e-6)
    assert np.all(frame.segmentation == TABLE_ID)
    # The table is wood-coloured: no channel reaches the authors' 180.
    assert frame.rgb.max() < 180


def test_box_and_cylinder_tops_and_footprints() -> None:
    box = Box(center_xy=(0.55, 0.30), size=(0.06, 0.04, 0.10), yaw=0.0)
    cyl = Cylinder(center_xy=(0.65, 0.30), radius=0.03, height=0.15)
    scene = TableScene(objects=(box, cyl))
    f2 = INTRINSICS.fx * INTRINSICS.fy
    for oid, (x, y), top, area in ((1, box.center_xy, 0.10, 0.06 * 0.04), (2, cyl.center_xy, 0.15, np.pi * 0.03**2)):
        # Straight above an object's centre, its top is the only face seen: depth = camera height - its height.
        frame = render(scene, INTRINSICS, straight_down(x, y, 0.60), depth_model=DepthModel.ideal())
        seg, depth = frame.segmentation, frame.depth
        assert np.allclose(depth[seg == oid], 0.60 - top, atol=1e-6)
        # A face of area A at depth z covers A * fx * fy / z^2 pixels.
        assert np.sum(seg == oid) == pytest.approx(area * f2 / (0.60 - top) ** 2, rel=0.03)
        # Back-projected, the top sits where the object stands.
        assert np.allclose(object_points(frame, oid).mean(axis=0), (x, y, top), atol=1e-3)
        # Object pixels keep their bright colour under the shading.
        assert np.all(frame.rgb[seg == oid].max(axis=1) >= 180)


def test_oblique_view_sees_sides_and_yawed_box_footprint() -> None:
    box = Box(center_xy=(0.60, 0.30), size=(0.08, 0.03, 0.10), yaw=np.pi / 4)
    frame = render(TableScene(objects=(box,)), INTRINSICS, look_at((0.30, 0.30, 0.40), (0.60, 0.30, 0.05)),
                   depth_model=DepthModel.ideal())
    pts = object_points(frame, 1)
    # Every visible point lies on the box's surface: inside its rotated footprint, between table and top.
    c, s = np.cos(-np.pi / 4), np.sin(-np.pi / 4)
    dx, dy = pts[:, 0] - 0.6, pts[:, 1] - 0.3
    local = np.column_stack([c * dx - s * dy, s * dx + c * dy])
    assert np.all(np.abs(local[:, 0]) <= 0.04 + 1e-6) and np.all(np.abs(local[:, 1]) <= 0.015 + 1e-6)
    assert pts[:, 2].min() >= -1e-6 and pts[:, 2].max() <= 0.10 + 1e-6
    # The side faces are seen too (points well below the top).
    assert np.mean(pts[:, 2] < 0.09) > 0.2


def test_background_floor_and_wall() -> None:
    frame = render(TableScene(), SMALL, look_at((0.2, 0.0, 0.4), (2.0, 0.0, 0.0)), depth_model=DepthModel.ideal())
    bg = frame.segmentation == BACKGROUND_ID
    assert bg.mean() > 0.3 and (frame.segmentation == TABLE_ID).mean() > 0.1
    pts = transform_points(frame.base_T_camera, back_project(np.where(bg, frame.depth, 0), SMALL))
    on_wall = np.isclose(pts[:, 0], 2.2, atol=1e-4)
    on_floor = np.isclose(pts[:, 2], -0.75, atol=1e-4)
    assert np.all(on_wall | on_floor) and on_wall.any()


def test_depth_noise_grows_with_distance_squared() -> None:
    model = DepthModel(noise_coefficient=0.002, dropout_fraction=0.0, min_range_m=0.0)
    for height in (0.5, 1.0):
        frame = render(TableScene(), SMALL, straight_down(0.4, 0.0, height), depth_model=model,
                       rng=np.random.default_rng(0))
        assert np.std(frame.depth - height) == pytest.approx(0.002 * height**2, rel=0.05)
        assert abs(np.mean(frame.depth - height)) < 0.002 * height**2 / 10


def test_dropouts_and_minimum_range() -> None:
    frame = render(TableScene(), SMALL, straight_down(0.6, 0.3, 0.5), depth_model=DepthModel(dropout_fraction=0.1),
                   rng=np.random.default_rng(0))
    assert np.mean(frame.depth == 0) == pytest.approx(0.1, abs=0.01)
    # Segmentation is ground truth: dropped pixels keep their id.
    assert np.all(frame.segmentation == TABLE_ID)
    close = render(TableScene(), SMALL, straight_down(0.6, 0.3, 0.25))
    assert np.all(close.depth == 0)
    far = render(TableScene(), SMALL, straight_down(0.6, 0.3, 0.5), depth_model=DepthModel(max_range_m=0.4))
    assert np.all(far.depth == 0)


def test_render_is_deterministic_for_a_seed() -> None:
    scene = random_scene(np.random.default_rng(0), 4)
    pose = look_at((0.3, 0.35, 0.55), (0.65, 0.35, 0.0))
    a = render(scene, SMALL, pose, rng=np.random.default_rng(5))
    b = render(scene, SMALL, pose, rng=np.random.default_rng(5))
    c = render(scene, SMALL, pose, rng=np.random.default_rng(6))
    assert np.array_equal(a.depth, b.depth) and np.array_equal(a.rgb, b.rgb)
    assert not np.array_equal(a.depth, c.depth)


def test_object_behind_the_camera_is_not_drawn() -> None:
    scene = TableScene(objects=(Cylinder((0.1, 0.3), 0.03, 0.1),))
    frame = render(scene, SMALL, look_at((0.4, 0.3, 0.3), (0.8, 0.3, 0.0)))
    assert not np.any(frame.segmentation == 1)


@pytest.mark.parametrize("seed", range(5))
def test_random_scene_objects_are_apart_and_distinct(seed: int) -> None:
    scene = random_scene(np.random.default_rng(seed), 6, min_gap=0.03)
    assert len(scene.objects) == 6
    assert len({o.color for o in scene.objects}) == 6 and all(o.color in OBJECT_PALETTE for o in scene.objects)
    for i, a in enumerate(scene.objects):
        assert 0.5 <= a.center_xy[0] <= 0.8 and 0.15 <= a.center_xy[1] <= 0.55
        for b in scene.objects[i + 1:]:
            gap = np.hypot(a.center_xy[0] - b.center_xy[0], a.center_xy[1] - b.center_xy[1])
            assert gap >= a.footprint_radius + b.footprint_radius + 0.03
    again = random_scene(np.random.default_rng(seed), 6, min_gap=0.03)
    assert again == scene


def test_random_scene_rejects_impossible_requests() -> None:
    with pytest.raises(ValueError, match="n_objects"):
        random_scene(np.random.default_rng(0), 9)
    with pytest.raises(ValueError, match="could not place"):
        random_scene(np.random.default_rng(0), 6, region_x=(0.5, 0.6), region_y=(0.2, 0.3), max_tries=50)


unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(eye=st.tuples(unit, unit, st.floats(0.1, 1.0)), target=st.tuples(unit, unit, st.floats(-0.5, 0.5)))
def test_look_at_is_a_right_handed_pose_facing_the_target(eye: tuple, target: tuple) -> None:
    eye_v, target_v = np.array(eye), np.array(target)
    if np.linalg.norm(target_v - eye_v) < 1e-3:
        return
    pose = look_at(eye_v, target_v)
    rot = pose[:3, :3]
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(rot), 1.0)
    assert np.allclose(pose[:3, 3], eye_v)
    forward = (target_v - eye_v) / np.linalg.norm(target_v - eye_v)
    assert np.allclose(rot[:, 2], forward, atol=1e-9)
    # Image "down" (camera +y) never points up in the world, so the table is at the image bottom. Within 1e-6
    # of looking straight down look_at takes the base x axis as "up": there "down" may tilt up by that much.
    assert rot[2, 1] <= 1e-6
    # The transform and its inverse round-trip points.
    pts = np.array([eye, target, (0.3, -0.2, 0.1)], dtype=float)
    assert np.allclose(transform_points(invert_transform(pose), transform_points(pose, pts)), pts, atol=1e-9)


def test_look_at_straight_down_uses_the_fallback_up() -> None:
    rot = look_at((0.5, 0.2, 0.6), (0.5, 0.2, 0.0))[:3, :3]
    assert np.allclose(rot[:, 2], (0, 0, -1))
    assert np.allclose(np.abs(rot[:, 0]) + np.abs(rot[:, 1]), (1, 1, 0))
    with pytest.raises(ValueError, match="coincide"):
        look_at((0.5, 0.2, 0.6), (0.5, 0.2, 0.6))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), stride=st.integers(1, 3))
def test_back_project_then_project_returns_the_pixels(seed: int, stride: int) -> None:
    rng = np.random.default_rng(seed)
    intr = CameraIntrinsics(40, 30, float(rng.uniform(20, 60)), float(rng.uniform(20, 60)),
                            float(rng.uniform(15, 25)), float(rng.uniform(10, 20)))
    depth = rng.uniform(0.1, 5.0, (30, 40)) * (rng.random((30, 40)) > 0.3)
    pts = back_project(depth, intr, stride)
    v, u = np.nonzero(depth[::stride, ::stride] > 0)
    assert pts.shape == (len(v), 3)
    assert np.allclose(project(pts, intr), np.column_stack([u * stride, v * stride]), atol=1e-9)
    assert np.allclose(pts[:, 2], depth[::stride, ::stride][v, u])


def test_back_project_rejects_a_mismatched_image() -> None:
    with pytest.raises(ValueError, match="depth image is"):
        back_project(np.ones((10, 10)), SMALL)
