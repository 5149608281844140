"""A faithful re-implementation of the paper's authors' perception pipeline (the benchmark's baseline).

From their public ROS code (design 7.5); none of their
code is copied, and the steps are vectorised numpy, each done the cheapest way we know (the colour test before
back-projection, a linear voxel key), so that the comparison measures their method, not ROS or a slow port:

1. every pixel with depth becomes a point (camera frame, OpenCV axes);
2. kept when any RGB channel is >= 180 (their table removal is by colour) and the point is more than 0.1 m
   from the camera (Euclidean distance);
3. transformed to the base frame (they used their own Gen3 forward kinematics; here ``frame.base_T_camera``);
4. cropped to x in (0, 1.17), y in (0.20, 0.70), z in (-0.005, 10) metres;
5. a 5 cm voxel grid, one mean point per occupied voxel (the grid anchored as Open3D's
   ``voxel_down_sample`` anchors it: half a voxel below the cloud's minimum corner);
6. skipped when there are fewer voxels than k (k given, as YOLO would give it);
7. scikit-learn ``KMeans(k, random_state=0, n_init=5, max_iter=200)``;
8. a fixed offset (+0.025 m in x, -0.01 m in y) added to every centroid (their camera calibration).
"""

from __future__ import annotations

import numpy as np
from sklearn.cluster import KMeans

from vosa.camera import RGBDFrame, transform_points

COLOUR_THRESHOLD = 180
MIN_CAMERA_DISTANCE_M = 0.1
CROP_MIN = np.array([0.0, 0.20, -0.005])
CROP_MAX = np.array([1.17, 0.70, 10.0])
VOXEL_SIZE_M = 0.05
OFFSET = np.array([0.025, -0.01, 0.0])


def authors_centroids(frame: RGBDFrame, k: int, *, offset: bool = True) -> np.ndarray | None:
    """The authors' k intents (k, 3) for ``frame``, base frame, metres; None when fewer voxels than k.

    offset: add their fixed calibration offset (+0.025 m x, -0.01 m y), as their code does; False gives the
    centroids without it (a fairer accuracy comparison on simulated frames, whose poses are exact).
    """
    if k <= 0:
        return np.zeros((0, 3))
    intr = frame.intrinsics
    # The colour test comes first: it keeps the same points as testing after back-projection, with less work.
    bright = np.max(frame.rgb, axis=2) >= COLOUR_THRESHOLD
    v, u = np.nonzero(bright & (frame.depth > 0))
    z = frame.depth[v, u].astype(float)
    cam = np.column_stack([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z])
    far = np.einsum("ij,ij->i", cam, cam) > MIN_CAMERA_DISTANCE_M**2
    pts = transform_points(frame.base_T_camera, cam[far])
    pts = pts[np.all((pts > CROP_MIN) & (pts < CROP_MAX), axis=1)]
    if len(pts) == 0:
        return None
    grid_min = pts.min(axis=0) - VOXEL_SIZE_M / 2.0
    keys = np.floor((pts - grid_min) / VOXEL_SIZE_M).astype(np.int64)
    dims = keys.max(axis=0) + 1
    linear = keys[:, 0] + dims[0] * (keys[:, 1] + dims[1] * keys[:, 2])
    _, inverse, counts = np.unique(linear, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    voxels = np.stack([np.bincount(inverse, weights=pts[:, a]) for a in range(3)], axis=1) / counts[:, None]
    if len(voxels) < k:
        return None
    centres = KMeans(n_clusters=k, random_state=0, n_init=5, max_iter=200).fit(voxels).cluster_centers_
    return centres + OFFSET if offset else centres
