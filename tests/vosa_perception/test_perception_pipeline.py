"""perceive() on synthetic RGB-D frames (design 1.1): counts, centroids, table/background removal, freezing.

The reference for every centroid is the centroid of the object's visible surface: the mean of the base-frame
points of the pixels that the noise-free frame's segmentation mask gives to the object, above the table-removal
threshold (``vosa.synthetic.visible_surface_centroid``). Frames under test carry D435i-like noise and dropouts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from tests.vosa_perception.helpers import INTRINSICS, reference_centroids, render_pair, sensing_pose
from vosa.counting import GeometricCounter, OracleCounter
from vosa.intents import Intent, IntentSet
from vosa.perception import PerceptionConfig, above_table_cloud, fit_table_plane, perceive
from vosa.synthetic import BACKGROUND_ID, Box, Cylinder, DepthModel, TableScene, random_scene, render

CONFIG = PerceptionConfig()
TOLERANCE_M = 0.01

# Camera poses around the table region (x 0.50-0.80, y 0.15-0.55): from behind the objects, from each side,
# straight down, from the far side looking back at the robot, and a low oblique view that sees the floor and the
# wall beyond the table.
POSES = {
    "behind": ((0.30, 0.35, 0.60), (0.65, 0.35, 0.0)),
    "right": ((0.50, 0.00, 0.60), (0.65, 0.35, 0.0)),
    "left": ((0.50, 0.70, 0.60), (0.65, 0.35, 0.0)),
    "down": ((0.65, 0.35, 0.75), (0.65, 0.35, 0.0)),
    "far_side": ((1.00, 0.35, 0.60), (0.65, 0.35, 0.0)),
    "low": ((0.15, 0.35, 0.40), (0.75, 0.35, 0.05)),
}


def match(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distances of the one-to-one matching that minimises the total distance."""
    cost = np.linalg.norm(truth[:, None, :] - found[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols]


CASES = [(name, seed, n) for seed, (name, n) in enumerate(
    [("behind", 1), ("behind", 4), ("right", 2), ("right", 5), ("left", 3), ("left", 6),
     ("down", 4), ("down", 6), ("far_side", 3), ("far_side", 5), ("low", 2), ("low", 3)])]


@pytest.mark.parametrize(("pose_name", "seed", "n_objects"), CASES)
def test_counts_and_centroids_on_noisy_frames(pose_name: str, seed: int, n_objects: int) -> None:
    scene = random_scene(np.random.default_rng(100 + seed), n_objects, min_gap=0.03)
    pose = sensing_pose(*POSES[pose_name])
    noisy, clean = render_pair(scene, pose, seed)
    refs = reference_centroids(clean, n_objects, CONFIG.table_height_m + CONFIG.height_threshold_m)
    assert all(r is not None for r in refs), "test scene: every object must be in view"

    result = perceive(noisy, CONFIG, GeometricCounter())

    assert not result.frozen, result.reason
    assert result.count == n_objects
    assert len(result.intents) == n_objects
    errors = match(result.positions, np.array(refs))
    assert errors.max() < TOLERANCE_M, f"centroid errors {np.round(errors * 1000, 1)} mm"
    for intent in result.intents:
        assert intent.point_count > 0
        assert np.all(intent.extent > 0) and np.all(intent.extent < 0.25)
        assert CONFIG.height_threshold_m < intent.top_height < 0.25
    assert result.time == noisy.time


def test_intent_details_match_the_object() -> None:
    box = Box(center_xy=(0.62, 0.30), size=(0.06, 0.04, 0.12), yaw=0.0)
    scene = TableScene(objects=(box,))
    noisy, _ = render_pair(scene, sensing_pose((0.62, 0.30, 0.70), (0.62, 0.30, 0.0)), seed=3,
                           depth_model=DepthModel(dropout_fraction=0.0))
    (intent,) = perceive(noisy, CONFIG, GeometricCounter()).intents
    # Seen from straight above only the top face is visible: its centre, the box's height, its 6 x 4 cm size.
    assert np.allclose(intent.position, (0.62, 0.30, 0.12), atol=0.002)
    assert intent.top_height == pytest.approx(0.12, abs=0.003)
    assert intent.extent[:2] == pytest.approx((0.06, 0.04), abs=0.006)


def test_background_beyond_the_table_is_removed() -> None:
    scene = random_scene(np.random.default_rng(7), 3)
    noisy, clean = render_pair(scene, sensing_pose(*POSES["low"]), seed=7)
    # The view must really contain floor or wall, or this test proves nothing.
    assert np.mean(clean.segmentation == BACKGROUND_ID) > 0.1
    result = perceive(noisy, CONFIG, GeometricCounter())
    assert result.count == 3
    # Nothing beyond the table edge (x 1.1) nor below its top becomes an intent.
    assert np.all(result.positions[:, 0] < 1.1) and np.all(result.positions[:, 2] > 0)
    # The floor goes with the height cut whatever the box; the wall (x = 2.2 m, within the 3 m range here) goes
    # only with the workspace crop: a box reaching past it sees the wall as one more "object".
    deep = dataclasses.replace(CONFIG, workspace_min=(0.0, -3.0, -1.0), workspace_max=(3.0, 3.0, 1.0))
    wide = perceive(noisy, deep, GeometricCounter())
    assert wide.count == 4
    assert np.isclose(wide.positions[:, 0].max(), 2.2, atol=0.01)
    assert np.all(wide.positions[:, 2] > 0)


def test_empty_table_gives_an_empty_unfrozen_set() -> None:
    noisy, _ = render_pair(TableScene(), sensing_pose(*POSES["behind"]), seed=1)
    previous = IntentSet(intents=(Intent(position=np.array([0.6, 0.3, 0.05])),))
    result = perceive(noisy, CONFIG, GeometricCounter(), previous)
    assert result.intents == () and not result.frozen and result.count == 0


def test_camera_closer_than_the_minimum_range_freezes_the_set() -> None:
    scene = TableScene(objects=(Cylinder(center_xy=(0.65, 0.35), radius=0.03, height=0.10),))
    previous = IntentSet(intents=(Intent(position=np.array([0.65, 0.35, 0.07]), point_count=99),), time=1.0)
    # 0.25 m above the table, looking straight down: the table is nearer than the D435i's 0.28 m.
    frame = render(scene, INTRINSICS, sensing_pose((0.60, 0.35, 0.25), (0.60, 0.35, 0.0)), time=2.0)
    result = perceive(frame, CONFIG, GeometricCounter(), previous)
    assert result.frozen
    assert "too close" in result.reason
    assert result.intents == previous.intents
    assert result.time == 2.0
    # Without a previous set, a frozen result is empty.
    assert perceive(frame, CONFIG, GeometricCounter()).intents == ()


def test_optical_axis_rule_alone_freezes() -> None:
    # Low and oblique: the optical axis meets the table 0.27 m away, yet 45 % of the pixels see it farther than
    # 0.28 m; with the pixel rule relaxed to 30 %, only the axis rule can freeze this frame.
    relaxed = dataclasses.replace(CONFIG, min_valid_fraction=0.3)
    near = render(TableScene(), INTRINSICS, sensing_pose((0.4, 0.3, 0.18), (0.6, 0.3, 0.0)))
    cloud = above_table_cloud(near, relaxed)
    assert cloud.axis_table_distance_m == pytest.approx(0.269, abs=0.001) and cloud.valid_fraction > 0.3
    result = perceive(near, relaxed, GeometricCounter())
    assert result.frozen and "optical axis meets the table at 0.269 m" in result.reason
    farther = render(TableScene(), INTRINSICS, sensing_pose((0.4, 0.3, 0.18), (0.7, 0.3, 0.0)))
    assert not perceive(farther, relaxed, GeometricCounter()).frozen


def test_object_filling_the_view_below_minimum_range_freezes_the_set() -> None:
    # The table is far enough along the optical axis (0.45 m), but a wide object right under the camera fills
    # most of the image at 0.15 m, where the sensor reads 0.
    scene = TableScene(objects=(Box(center_xy=(0.65, 0.35), size=(0.4, 0.4, 0.30)),))
    frame = render(scene, INTRINSICS, sensing_pose((0.65, 0.35, 0.45), (0.65, 0.35, 0.0)))
    cloud = above_table_cloud(frame, CONFIG)
    assert cloud.axis_table_distance_m > CONFIG.min_depth_m
    result = perceive(frame, CONFIG, GeometricCounter())
    assert result.frozen and "pixels facing the table have depth of at least 0.28 m" in result.reason


def test_far_background_does_not_freeze() -> None:
    # Looking across the table at a wall beyond the 3 m range: most depths are "too far", none too close.
    scene = TableScene(objects=(Cylinder(center_xy=(0.70, 0.35), radius=0.03, height=0.10),), wall_x=6.0,
                       floor_height=-30.0)
    frame = render(scene, INTRINSICS, sensing_pose((0.30, 0.35, 0.30), (1.50, 0.35, 0.10)))
    assert np.mean(frame.depth > CONFIG.max_depth_m) > 0.5
    result = perceive(frame, CONFIG, GeometricCounter())
    assert not result.frozen and result.count == 1


def test_camera_just_inside_the_valid_range_updates() -> None:
    scene = TableScene(objects=(Cylinder(center_xy=(0.60, 0.35), radius=0.03, height=0.05),))
    # The cylinder's top 0.285 m from the camera: 5 mm beyond the 0.28 m minimum range.
    frame = render(scene, INTRINSICS, sensing_pose((0.60, 0.35, 0.335), (0.60, 0.35, 0.0)))
    result = perceive(frame, CONFIG, GeometricCounter())
    assert not result.frozen and result.count == 1


def test_object_top_inside_the_minimum_range_freezes_with_the_table_still_in_view() -> None:
    # Descending onto a can: its top 0.25 m from the camera reads 0 while the table around it reads fine.
    scene = TableScene(objects=(Cylinder(center_xy=(0.60, 0.35), radius=0.033, height=0.10),))
    seen = perceive(render(scene, INTRINSICS, sensing_pose((0.60, 0.35, 0.45), (0.60, 0.35, 0.0))), CONFIG,
                    GeometricCounter())
    assert not seen.frozen and seen.count == 1
    close = render(scene, INTRINSICS, sensing_pose((0.60, 0.35, 0.35), (0.60, 0.35, 0.0)))
    # Unknown before: the enclosed blind region freezes the (empty) set.
    blind = perceive(close, CONFIG, GeometricCounter())
    assert blind.frozen and "region" in blind.reason and blind.intents == ()
    # Known before: the known object's top inside the range freezes the set, and the intent is carried over.
    kept = perceive(close, CONFIG, GeometricCounter(), previous=seen)
    assert kept.frozen and "known object is 0.250 m away" in kept.reason
    assert np.array_equal(kept.positions, seen.positions)


def test_fewer_voxels_than_k_freezes_the_set() -> None:
    scene = TableScene(objects=(Cylinder(center_xy=(0.60, 0.35), radius=0.03, height=0.08),))
    noisy, _ = render_pair(scene, sensing_pose(*POSES["behind"]), seed=2)
    result = perceive(noisy, CONFIG, OracleCounter(5000))
    assert result.frozen and result.count == 5000 and "voxels for 5000 objects" in result.reason


def test_oracle_k_clusters_with_kmeans_plus_plus() -> None:
    scene = random_scene(np.random.default_rng(11), 3, min_gap=0.06)
    noisy, clean = render_pair(scene, sensing_pose(*POSES["behind"]), seed=11)
    refs = np.array(reference_centroids(clean, 3, 0.01))
    result = perceive(noisy, CONFIG, OracleCounter(3))
    assert result.count == 3 and len(result.intents) == 3
    assert match(result.positions, refs).max() < TOLERANCE_M
    # Seeded: the same frame gives the same intents.
    again = perceive(noisy, CONFIG, OracleCounter(3))
    assert np.array_equal(again.positions, result.positions)


def test_plane_fit_removes_a_table_higher_than_configured() -> None:
    scene = random_scene(np.random.default_rng(5), 3, table_height=0.02)
    noisy, clean = render_pair(scene, sensing_pose(*POSES["behind"]), seed=5)
    # The configuration believes the table is at 0 m: the threshold leaves the whole table top (2 cm) in, one
    # component that swallows the objects.
    by_threshold = perceive(noisy, CONFIG, GeometricCounter())
    assert by_threshold.count == 1 and by_threshold.intents[0].point_count > 20000
    plane = dataclasses.replace(CONFIG, table_removal="plane")
    result = perceive(noisy, plane, GeometricCounter())
    assert result.count == 3
    refs = np.array(reference_centroids(clean, 3, 0.02 + CONFIG.height_threshold_m))
    assert match(result.positions, refs).max() < TOLERANCE_M


def test_table_plane_fit_ignores_object_bases() -> None:
    rng = np.random.default_rng(4)
    xy = rng.uniform([0.3, -0.2], [0.9, 0.6], (4000, 2))
    # A tilted table, 2 mm noise; 30 % of the band's points are object sides 1-3 cm above it.
    table = 0.015 + 0.02 * xy[:, 0] - 0.01 * xy[:, 1] + rng.normal(0, 0.002, len(xy))
    lift = np.where(rng.random(len(xy)) < 0.3, rng.uniform(0.01, 0.03, len(xy)), 0.0)
    pts = np.column_stack([xy, table + lift])
    a, b, c = fit_table_plane(pts, table_height=0.02, band=0.03)
    assert (a, b, c) == pytest.approx((0.02, -0.01, 0.015), abs=1e-3)
    # A plain least-squares fit is lifted by the sides by several millimetres.
    naive = np.linalg.lstsq(np.column_stack([xy, np.ones(len(xy))]), pts[:, 2], rcond=None)[0]
    assert naive[2] - 0.015 > 0.004
    # Too few points in the band: the configured horizontal plane.
    assert np.array_equal(fit_table_plane(pts[:2], 0.02, 0.03), [0.0, 0.0, 0.02])


def test_a_speck_too_small_to_count_does_not_pull_a_centroid() -> None:
    big = Cylinder(center_xy=(0.62, 0.35), radius=0.04, height=0.10)
    speck = Box(center_xy=(0.62, 0.425), size=(0.012, 0.012, 0.025))
    noisy, clean = render_pair(TableScene(objects=(big, speck)), sensing_pose(*POSES["behind"]), seed=4)
    cloud = above_table_cloud(noisy, CONFIG)
    comp = GeometricCounter().components(cloud.voxel_points, CONFIG)
    assert comp.count == 1 and np.any(comp.labels == -1), "test scene: the speck must be seen, and too small"
    result = perceive(noisy, CONFIG, GeometricCounter())
    (ref,) = reference_centroids(clean, 1, 0.01)
    assert result.count == 1 and np.linalg.norm(result.positions[0] - ref) < 0.001


def test_stride_one_and_two_agree() -> None:
    scene = random_scene(np.random.default_rng(21), 4)
    noisy, _ = render_pair(scene, sensing_pose(*POSES["behind"]), seed=21)
    full = perceive(noisy, dataclasses.replace(CONFIG, stride=1), GeometricCounter())
    half = perceive(noisy, CONFIG, GeometricCounter())
    assert full.count == half.count == 4
    assert match(full.positions, half.positions).max() < 0.003
    # A quarter of the pixels: about a quarter of the points.
    ratio = sum(i.point_count for i in full.intents) / sum(i.point_count for i in half.intents)
    assert 3.5 < ratio < 4.5


@pytest.mark.parametrize(("pose_name", "seed", "n_objects"), CASES[1::3])
def test_simulation_resolution_320x240(pose_name: str, seed: int, n_objects: int) -> None:
    # The simulation renders 320x240 by default (same field of view): the default stride still sees enough.
    small = INTRINSICS.scaled(320, 240)
    scene = random_scene(np.random.default_rng(100 + seed), n_objects, min_gap=0.03)
    noisy, clean = render_pair(scene, sensing_pose(*POSES[pose_name]), seed, intrinsics=small)
    refs = np.array(reference_centroids(clean, n_objects, 0.01))
    result = perceive(noisy, CONFIG, GeometricCounter())
    assert result.count == n_objects
    assert match(result.positions, refs).max() < TOLERANCE_M


def test_intents_sorted_by_x_then_y() -> None:
    scene = random_scene(np.random.default_rng(8), 5)
    noisy, _ = render_pair(scene, sensing_pose(*POSES["down"]), seed=8)
    pos = perceive(noisy, CONFIG, GeometricCounter()).positions
    assert [tuple(p) for p in pos] == sorted(tuple(p) for p in pos)


def test_bad_inputs_fail_loudly() -> None:
    noisy, _ = render_pair(TableScene(), sensing_pose(*POSES["behind"]), seed=0)
    small = dataclasses.replace(noisy, depth=noisy.depth[:100])
    with pytest.raises(ValueError, match="depth image is"):
        perceive(small, CONFIG, GeometricCounter())
    with pytest.raises(ValueError, match="workspace_min"):
        PerceptionConfig(workspace_min=(1.0, 0.0, 0.0), workspace_max=(0.5, 1.0, 1.0))
    with pytest.raises(ValueError, match="table_removal"):
        PerceptionConfig(table_removal="ransac")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="min_depth_m"):
        PerceptionConfig(min_depth_m=3.0, max_depth_m=0.3)
    with pytest.raises(ValueError, match="stride"):
        PerceptionConfig(stride=0)
