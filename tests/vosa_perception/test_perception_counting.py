"""Object counters (design 1.2): the geometric counter's components, the oracle, make_counter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.vosa_perception.helpers import INTRINSICS, sensing_pose
from vosa.counting import (
    COUNTER_NAMES,
    GeometricCounter,
    LabellingCounter,
    ObjectCounter,
    OracleCounter,
    make_counter,
)
from vosa.perception import PerceptionConfig, above_table_cloud
from vosa.synthetic import Box, Cylinder, TableScene, render

CONFIG = PerceptionConfig()


def blob(rng: np.random.Generator, centre: tuple[float, float], radius: float, n: int) -> np.ndarray:
    """``n`` points spread over a disc footprint of ``radius`` at ``centre``, heights 1-10 cm (metres)."""
    ang = rng.uniform(0, 2 * np.pi, n)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    return np.column_stack([centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang), rng.uniform(0.01, 0.1, n)])


def test_components_of_separate_blobs() -> None:
    rng = np.random.default_rng(0)
    pts = np.concatenate([blob(rng, (0.5, 0.2), 0.03, 400), blob(rng, (0.7, 0.2), 0.03, 400),
                          blob(rng, (0.6, 0.45), 0.04, 600)])
    comp = GeometricCounter().components(pts, CONFIG)
    assert comp.count == 3
    # Each blob is exactly one component, and each component's centroid is its blob's mean.
    for start, stop in ((0, 400), (400, 800), (800, 1400)):
        labels = comp.labels[start:stop]
        assert np.all(labels == labels[0]) and labels[0] >= 0
        assert np.allclose(comp.centroids[labels[0]], pts[start:stop].mean(axis=0))
    assert len(set(comp.labels.tolist())) == 3


def test_small_components_are_not_counted_and_labelled_minus_one() -> None:
    rng = np.random.default_rng(1)
    speck = np.array([[0.9, -0.3, 0.05], [0.905, -0.3, 0.05]])
    pts = np.concatenate([blob(rng, (0.5, 0.2), 0.03, 300), speck])
    comp = GeometricCounter().components(pts, CONFIG)
    assert comp.count == 1
    assert np.all(comp.labels[-2:] == -1) and np.all(comp.labels[:-2] == 0)
    # The threshold is the counter's own when given, else the configuration's.
    assert GeometricCounter(min_points=2).count(pts, None, CONFIG) == 2
    assert GeometricCounter().count(pts, None, dataclasses.replace(CONFIG, min_cluster_points=2)) == 2
    assert GeometricCounter(min_points=301).count(pts, None, CONFIG) == 0


def test_flat_components_are_not_objects() -> None:
    rng = np.random.default_rng(2)
    pts = blob(rng, (0.5, 0.2), 0.03, 300)
    flat = blob(rng, (0.7, 0.2), 0.05, 300)
    flat[:, 2] = rng.uniform(0.011, 0.018, len(flat))  # table noise that rose over the 1 cm threshold
    both = np.concatenate([pts, flat])
    comp = GeometricCounter().components(both, CONFIG)
    assert comp.count == 1 and np.all(comp.labels[300:] == -1)
    assert GeometricCounter(min_height_m=0.01).count(both, None, CONFIG) == 2
    # Heights count from the configured table.
    raised = dataclasses.replace(CONFIG, table_height_m=0.05)
    assert pts[:, 2].max() > 0.07
    assert GeometricCounter().count(pts, None, raised) == 1
    assert GeometricCounter().count(pts, None, dataclasses.replace(CONFIG, table_height_m=0.2)) == 0


def test_noisy_table_seen_from_high_up() -> None:
    # Twice the D435i-like noise, 0.75 m above the table: sigma 4.5 mm lifts ~1.5 % of the table over 1 cm.
    from tests.vosa_perception.helpers import render_pair
    from vosa.synthetic import DepthModel, random_scene

    scene = random_scene(np.random.default_rng(106), 4, min_gap=0.03)
    noisy, _ = render_pair(scene, sensing_pose((0.65, 0.35, 0.75), (0.65, 0.35, 0.0)), 6,
                           depth_model=DepthModel(noise_coefficient=0.008, dropout_fraction=0.02))
    cloud = above_table_cloud(noisy, CONFIG)
    assert GeometricCounter(min_height_m=0.0).count(cloud.voxel_points, noisy, CONFIG) > 4
    assert GeometricCounter().count(cloud.voxel_points, noisy, CONFIG) == 4


def test_empty_cloud_counts_zero() -> None:
    comp = GeometricCounter().components(np.zeros((0, 3)), CONFIG)
    assert comp.count == 0 and comp.labels.shape == (0,) and comp.centroids.shape == (0, 3)


def test_connectivity_of_diagonal_cells() -> None:
    # Two cells that touch only at a corner: one object with 8-connectivity, two with 4-connectivity.
    cells = np.array([[0.105, 0.105, 0.05], [0.115, 0.115, 0.05]])
    pts = np.repeat(cells, 10, axis=0)
    assert GeometricCounter(min_points=1, connectivity=2).count(pts, None, CONFIG) == 1
    assert GeometricCounter(min_points=1, connectivity=1).count(pts, None, CONFIG) == 2


@pytest.mark.parametrize("direction_deg", [0.0, 30.0, 45.0, 90.0, 135.0])
@pytest.mark.parametrize("gap_m", [0.03, 0.05])
def test_objects_three_centimetres_apart_count_apart(direction_deg: float, gap_m: float) -> None:
    # Two cylinders (radius 3 cm and 4 cm) whose surfaces are gap_m apart along a direction, on a noisy frame.
    d = np.radians(direction_deg)
    c1 = np.array([0.62, 0.33])
    c2 = c1 + (0.03 + 0.04 + gap_m) * np.array([np.cos(d), np.sin(d)])
    scene = TableScene(objects=(Cylinder(tuple(c1), 0.03, 0.12), Cylinder(tuple(c2), 0.04, 0.07)))
    frame = render(scene, INTRINSICS, sensing_pose((0.64, 0.36, 0.65), (0.64, 0.36, 0.0)),
                   rng=np.random.default_rng(int(direction_deg)))
    cloud = above_table_cloud(frame, CONFIG)
    assert GeometricCounter().count(cloud.voxel_points, frame, CONFIG) == 2


def test_counts_on_a_row_of_boxes() -> None:
    boxes = tuple(Box(center_xy=(0.6, 0.15 + 0.09 * i), size=(0.05, 0.05, 0.08 + 0.02 * i), yaw=0.3 * i)
                  for i in range(5))
    frame = render(TableScene(objects=boxes), INTRINSICS, sensing_pose((0.35, 0.33, 0.6), (0.62, 0.33, 0.0)))
    cloud = above_table_cloud(frame, CONFIG)
    assert GeometricCounter().count(cloud.voxel_points, frame, CONFIG) == 5


def test_touching_objects_merge() -> None:
    # The documented limit: footprints 5 mm apart share grid cells' neighbourhoods and count as one.
    scene = TableScene(objects=(Cylinder((0.60, 0.33), 0.03, 0.1), Cylinder((0.665, 0.33), 0.03, 0.1)))
    frame = render(scene, INTRINSICS, sensing_pose((0.63, 0.33, 0.6), (0.63, 0.33, 0.0)))
    cloud = above_table_cloud(frame, CONFIG)
    assert GeometricCounter().count(cloud.voxel_points, frame, CONFIG) == 1


def test_oracle_counter() -> None:
    assert OracleCounter(3).count(np.zeros((0, 3)), None, CONFIG) == 3  # type: ignore[arg-type]
    seen = []
    oracle = OracleCounter(lambda frame: seen.append(frame) or 2)
    assert oracle.count(np.zeros((0, 3)), "frame", CONFIG) == 2  # type: ignore[arg-type]
    assert seen == ["frame"]
    with pytest.raises(ValueError, match="count >= 0"):
        OracleCounter(-1)
    with pytest.raises(ValueError, match="count >= 0"):
        OracleCounter(True)
    with pytest.raises(ValueError, match="integer >= 0"):
        OracleCounter(lambda frame: 1.5).count(np.zeros((0, 3)), None, CONFIG)  # type: ignore[arg-type]


def test_make_counter() -> None:
    geometric = make_counter("geometric", min_points=5)
    assert isinstance(geometric, GeometricCounter) and geometric.min_points == 5
    assert isinstance(geometric, LabellingCounter) and isinstance(geometric, ObjectCounter)
    oracle = make_counter("Oracle", count=4)
    assert isinstance(oracle, OracleCounter) and not isinstance(oracle, LabellingCounter)
    assert oracle.count(np.zeros((0, 3)), None, CONFIG) == 4  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="expected one of geometric, yolo, oracle"):
        make_counter("sam")
    with pytest.raises(ValueError, match="bad options"):
        make_counter("geometric", radius=3)
    with pytest.raises(ValueError, match="one option, count"):
        make_counter("oracle")
    assert COUNTER_NAMES == ("geometric", "yolo", "oracle")


def test_geometric_counter_rejects_bad_options() -> None:
    with pytest.raises(ValueError, match="cell_size_m"):
        GeometricCounter(cell_size_m=0.0)
    with pytest.raises(ValueError, match="min_points"):
        GeometricCounter(min_points=0)
    with pytest.raises(ValueError, match="connectivity"):
        GeometricCounter(connectivity=3)
    with pytest.raises(ValueError, match="min_height_m"):
        GeometricCounter(min_height_m=-0.01)
