"""Perception: one RGB-D frame -> the candidate intents G (paper section IV-B).

``perceive(frame, config, counter, previous)`` runs, in order:

1. back-projection of the depth image (metres, 0 invalid) with the pinhole intrinsics, and the transform to the
   base frame with ``frame.base_T_camera``;
2. dropping invalid depths, those outside the camera's valid range (``min_depth_m``-``max_depth_m``, the
   D435i's 0.28-3 m by default), and the farther pixel of every neighbouring pair whose points lie more than
   ``max_depth_step_m`` (default: the voxel size) apart horizontally along the line of sight: depth edges and
   surfaces seen at grazing incidence (from a level camera, a box's side face seen edge-on or a top face seen
   from just above it), whose samples lie centimetres apart and would form separate thin columns or rows on
   the counter's footprint grid, each counted as an object (on random front views of 1-6 objects, 32 of 192
   frames counted too many without it; none with it);
3. cropping to the workspace box and removing the table and background: points at most ``height_threshold_m``
   above the table (the known height, or a plane fitted to the points near it) go, and with them everything
   below the table top (floor) and outside the box (walls, a shelf behind the objects);
4. voxel downsampling: one point per occupied ``voxel_size_m`` cube (the mean of its points), on a grid
   anchored at the workspace's minimum corner so that it does not move between frames;
5. counting the objects with the pluggable counter: k;
6. k-means with that k: scikit-learn's ``KMeans`` (``kmeans_labels``: Lloyd's algorithm, one start, one
   thread), seeded from the geometric counter's component centroids when it gives k of them and from
   scikit-learn's seeded k-means++ otherwise (``kmeans_start``). The voxels are
   clustered on their footprint: z is scaled by ``kmeans_height_weight`` (default 0) first. The objects stand
   on the table, so x-y is what separates them, while with height in the distance a tall object's lower half
   lies nearer a short neighbour's centroid than its own, and plain 3-D k-means hands it over (on random
   scenes of 2-6 objects 3 cm apart, 5 in 40 had a centroid off by 2-7 cm that way; none in x-y);
7. one intent per cluster: the centroid of the cluster's points (all the back-projected points of its voxels,
   not the mean of its voxel means) plus ``intent_offset_m``, its point count, axis-aligned box (``lower``,
   ``extent``) and top height. Intents are sorted by x, then y. The centroid is the points' mean because voxel
   occupancy is fragile: a flat top face that lies within a millimetre of a voxel layer boundary fills one
   layer or two depending on the noise, which moves a voxel-weighted centroid by up to a centimetre from frame
   to frame; the mean of the points averages the noise out (k-means on the voxels still decides which points
   form which object).

The intent offset: a camera sees only the faces turned to it, so a centroid lies on them, not at the object's
centre. From the authors' sensing pose (the tool level, the camera looking along base +x from 0.145 m above
the table) the visible faces are the fronts: centroids fall about half an object's depth short in x (2.6 cm
for a 6.6 cm can). The authors added a fixed (+0.025, -0.01, 0) m to every centroid; ``intent_offset_m``
(default zero) does the same, so that the goals VOSA drives to lie at the objects' centres, where SAG's lie.

Freezing (``IntentSet.frozen`` True, the ``previous`` intents carried over, ``reason`` saying why): the paper
updates G only while the camera views the scene from within the manufacturer's viewing distance. A stereo
camera reads 0 both nearer than its minimum range and where it sees nothing it can range (the sky beyond the
maximum range, a black or shiny surface), so a 0 alone does not say "too close". The pixels that must read a
depth are those facing the table: whose ray meets the table plane inside the crop's footprint within the
maximum range (there the camera sees the table or an object in front of it). A frame is not trusted when

- the optical axis meets the table plane nearer than ``min_depth_m`` (the camera is closer to the table than
  the sensor's minimum range), or
- a previous intent's box (its cluster's points' box, up to its top) lies in the view nearer to the camera than
  ``min_depth_m``: the camera is too close to the object it was tracking to see it (from above it descends
  onto the top; from the front it drives up to the front face, which fills the view), or
- fewer than ``min_view_fraction`` of the pixels face the table: the camera looks away from the workspace, or
- one connected blind region (table-facing pixels reading 0 or under ``min_depth_m``) that does not touch the
  image's border covers more than ``max_blind_blob_fraction`` of the image: an object has come inside the
  minimum range (the top of a can the gripper descends onto reads 0 while the table around it still reads
  fine). Dropouts are scattered pixels and never form such a region; regions on the border are left out
  because an oblique view of the near table edge is blind there while the rest of the view is fine. A large
  enclosed hole also means the sensor cannot see that object (a shiny or black surface): as good a reason to
  wait. A 0 region above the table (a dark monitor on the wall) is not table-facing and freezes nothing; or
- fewer than ``min_valid_fraction`` of the table-facing pixels read a depth of at least ``min_depth_m``: an
  object fills the view below the minimum range (a level camera driven up to an object), or the frame has
  lost half its depth. Pixels that do not face the table (the room or the sky above it) never count: their
  0 says "nothing in range", not "too close"; depths beyond ``max_depth_m`` count as seen.

A frame is also frozen when it has fewer voxels than k (as the authors skip clustering). When k == 0 the set
is empty and not frozen: the camera sees the table clearly and nothing on it (e.g. after the last object was
picked up), which the predictor must know.

Limits from a front view: an object hidden behind another cannot be counted, and one split in two by a
narrower object standing in front of it (both sides of it visible, its middle hidden) counts twice; what
stands behind the objects (a shelf, a wall, a pedestal) is kept out by the crop (``workspace_max``'s x short of
it, ``workspace_min``'s y past it), not by the counter.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy import ndimage

from vosa.arrays import BoolArray, Float32Array, FloatArray, IndexArray
from vosa.camera import CameraIntrinsics, RGBDFrame
from vosa.counting import Components, LabellingCounter, ObjectCounter
from vosa.intents import Intent, IntentSet

if TYPE_CHECKING:
    from threadpoolctl import ThreadpoolController

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class PerceptionConfig:
    """What ``perceive`` needs to know; base frame, metres.

    workspace_min / workspace_max: the box (x, y, z) where objects can be; points outside are dropped.
    table_height_m: the table top's z. height_threshold_m: points at most this far above the table (or the fitted
    plane) are table. table_removal: "threshold" (the known height) or "plane" (a robust least-squares plane
    fitted to the points within ``plane_band_m`` of the known height, ``fit_table_plane``; for a table whose
    height or tilt is not known to the centimetre).
    min_depth_m / max_depth_m: the camera's valid depth range (D435i: 0.28-3.0 m). min_valid_fraction: below this
    share of the table-facing pixels reading at least ``min_depth_m``, the frame is frozen (see the module
    docstring). max_blind_blob_fraction: an enclosed blind region of table-facing pixels larger than this share
    of the image freezes the frame. min_view_fraction: below this share of the image facing the table inside the
    crop, the camera looks away and the frame is frozen. max_depth_step_m: neighbouring pixels whose points lie
    farther apart than this horizontally along the line of sight are a depth edge or a grazing surface, and the
    farther one is dropped (None: ``voxel_size_m``, the largest step the footprint grid bridges; inf: off).
    voxel_size_m: the downsampling cube edge (the authors used 0.05). min_cluster_points: the smallest object
    counted and clustered, in voxels (about square centimetres of visible surface at 1 cm voxels).
    seed: seeds k-means++ when the counter gives no components to start from. stride: use every stride-th
    pixel in each direction (1: all; 2 quarters the work, still about 2 mm between samples at 0.6 m on a 640x480
    D435i image, so five per 1 cm voxel). kmeans_height_weight: the scale of z in k-means' distance (0: cluster
    the footprint; 1: plain 3-D k-means as the authors did). kmeans_max_iter / kmeans_tol: as scikit-learn's
    ``max_iter`` / ``tol``. intent_offset_m: (x, y, z) metres, base frame, added to every cluster centroid to
    make the intent (default none; the authors' (0.025, -0.01, 0) makes up for front-face centroids, which lie
    about half an object's depth short of its centre in x when the camera looks along +x).
    """

    workspace_min: Vec3 = (0.0, -0.6, -0.05)
    workspace_max: Vec3 = (1.2, 0.8, 0.6)
    table_height_m: float = 0.0
    height_threshold_m: float = 0.01
    table_removal: Literal["threshold", "plane"] = "threshold"
    plane_band_m: float = 0.03
    min_depth_m: float = 0.28
    max_depth_m: float = 3.0
    min_valid_fraction: float = 0.5
    max_blind_blob_fraction: float = 0.02
    min_view_fraction: float = 0.05
    max_depth_step_m: float | None = None
    voxel_size_m: float = 0.01
    min_cluster_points: int = 10
    seed: int = 0
    stride: int = 2
    kmeans_height_weight: float = 0.0
    kmeans_max_iter: int = 300
    kmeans_tol: float = 1e-4
    intent_offset_m: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ValueError(f"PerceptionConfig: workspace_min {self.workspace_min} must be below workspace_max "
                             f"{self.workspace_max} on every axis")
        if self.table_removal not in ("threshold", "plane"):
            raise ValueError(
                f"PerceptionConfig: table_removal must be 'threshold' or 'plane', got {self.table_removal!r}"
            )
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise ValueError(f"PerceptionConfig: need 0 < min_depth_m < max_depth_m, got {self.min_depth_m}, "
                             f"{self.max_depth_m}")
        for name in ("voxel_size_m", "plane_band_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PerceptionConfig: {name} must be > 0, got {getattr(self, name)}")
        if self.height_threshold_m < 0:
            raise ValueError(f"PerceptionConfig: height_threshold_m must be >= 0, got {self.height_threshold_m}")
        if not 0 < self.max_blind_blob_fraction <= 1:
            raise ValueError(
                f"PerceptionConfig: max_blind_blob_fraction must be in (0, 1], got {self.max_blind_blob_fraction}"
            )
        for name in ("min_valid_fraction", "min_view_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"PerceptionConfig: {name} must be in [0, 1], got {getattr(self, name)}")
        if self.max_depth_step_m is not None and not self.max_depth_step_m > 0:
            raise ValueError(f"PerceptionConfig: max_depth_step_m must be > 0 (inf: off), got {self.max_depth_step_m}")
        offset = np.asarray(self.intent_offset_m, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"PerceptionConfig: intent_offset_m must be three finite numbers (x, y, z) in metres, "
                             f"got {self.intent_offset_m}")
        if self.kmeans_height_weight < 0:
            raise ValueError(f"PerceptionConfig: kmeans_height_weight must be >= 0, got {self.kmeans_height_weight}")
        if self.min_cluster_points < 1 or self.stride < 1 or self.kmeans_max_iter < 1:
            raise ValueError("PerceptionConfig: min_cluster_points, stride and kmeans_max_iter must be >= 1")


def back_project(depth: Float32Array, intrinsics: CameraIntrinsics, stride: int = 1) -> FloatArray:
    """(N, 3) camera-frame points (metres, OpenCV axes) of the pixels with depth > 0, in row-major order.

    depth: (H, W) metres along the optical axis, 0 invalid, matching ``intrinsics``. stride: every stride-th
    pixel of every stride-th row. A pixel (u, v) at depth z maps to ((u - cx) z / fx, (v - cy) z / fy, z).
    """
    _check_depth(depth, intrinsics)
    sub = np.asarray(depth)[::stride, ::stride]
    v, u = np.nonzero(sub > 0)
    z = sub[v, u].astype(float)
    return np.column_stack([(u * stride - intrinsics.cx) / intrinsics.fx * z,
                            (v * stride - intrinsics.cy) / intrinsics.fy * z, z])


def project(points_camera: FloatArray, intrinsics: CameraIntrinsics) -> FloatArray:
    """(N, 2) pixel coordinates (u, v) of (N, 3) camera-frame points with z > 0 (the inverse of ``back_project``)."""
    p = np.asarray(points_camera, dtype=float)
    return np.column_stack([intrinsics.fx * p[:, 0] / p[:, 2] + intrinsics.cx,
                            intrinsics.fy * p[:, 1] / p[:, 2] + intrinsics.cy])


def _check_depth(depth: Float32Array, intrinsics: CameraIntrinsics) -> None:
    shape = np.shape(depth)
    if shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth image is {shape}, the intrinsics say ({intrinsics.height}, {intrinsics.width})")


@dataclass(frozen=True, eq=False)
class Cloud:
    """The above-table points of one frame, base frame, metres (what ``perceive`` clusters).

    points: (N, 3) the cropped, table-free points. voxel_points: (V, 3) one per occupied voxel (its mean).
    voxel_of_point: (N,) the voxel index of each point. voxel_counts: (V,) points per voxel.
    view_fraction: share of the (subsampled) pixels whose ray meets the table top inside the crop's footprint
    within the maximum range: the pixels that must read a depth when the sensor can see (the table, or an
    object standing in front of it). valid_fraction: share of those pixels that read at least the minimum range
    (1 when there are none). axis_table_distance_m: where the optical axis meets the table plane, metres from
    the camera (inf when it points level or up). blind_blob_fraction: share of the image covered by its largest
    connected region of such table-facing pixels reading under the minimum range that does not touch the
    image's border (0 unless those blind pixels together exceed ``max_blind_blob_fraction``: a cheap gate).
    edge_fraction: share of the depth-reading pixels dropped as lying behind a depth step
    (``max_depth_step_m``).
    """

    points: FloatArray
    voxel_points: FloatArray
    voxel_of_point: IndexArray
    voxel_counts: IndexArray
    valid_fraction: float
    axis_table_distance_m: float
    blind_blob_fraction: float = 0.0
    view_fraction: float = 1.0
    edge_fraction: float = 0.0


def above_table_cloud(frame: RGBDFrame, config: PerceptionConfig) -> Cloud:
    """Steps 1-4 of perception on ``frame``: back-project, transform, filter, crop, remove the table, voxelise."""
    k = frame.intrinsics
    _check_depth(frame.depth, k)
    pose = np.asarray(frame.base_T_camera, dtype=float)
    r = [[float(pose[i, j]) for j in range(3)] for i in range(3)]
    t = [float(pose[i, 3]) for i in range(3)]
    s = config.stride
    # One contiguous float32 copy of the subsampled image: every later per-pixel operation streams it.
    depth = np.ascontiguousarray(frame.depth[::s, ::s], dtype=np.float32)
    h, w = depth.shape
    xn = ((np.arange(w) * s - k.cx) / k.fx).astype(np.float32)
    yn = ((np.arange(h) * s - k.cy) / k.fy).astype(np.float32)
    lo, hi = np.asarray(config.workspace_min, float), np.asarray(config.workspace_max, float)

    # A point's base-frame coordinates are linear in its depth along its pixel's ray, p = depth * ray(v, u) + t,
    # so the table cut and the z crop run on the whole image in a few float32 operations before anything else
    # is back-projected; only the (few) above-table pixels get their x and y. (Python floats keep it float32.)
    # numpy's stubs type a Python float times a float32 array as float64; numpy keeps it float32 (a weak scalar).
    ray_z: Float32Array = r[2][0] * xn[None, :] + r[2][1] * yn[:, None] + r[2][2]  # type: ignore[assignment]
    facing = _table_facing(ray_z, xn, yn, r, t, lo, hi, config)
    not_near = depth >= config.min_depth_m
    n_facing = int(np.count_nonzero(facing))
    # Only the table-facing pixels must read a depth: elsewhere a 0 is as likely "too far" or "too dark" (a
    # stereo camera reads 0 beyond its range, at the sky, on black surfaces) as "too close".
    valid_fraction = int(np.count_nonzero(not_near & facing)) / n_facing if n_facing else 1.0
    valid = not_near & (depth <= config.max_depth_m)
    step = config.voxel_size_m if config.max_depth_step_m is None else config.max_depth_step_m
    behind_edge = _behind_depth_steps(depth, step, xn, yn, r) if np.isfinite(step) else None
    n_behind = 0
    if behind_edge is not None:
        n_behind = int(np.count_nonzero(behind_edge & valid))
        valid &= ~behind_edge
    axis_dist = (config.table_height_m - t[2]) / r[2][2] if r[2][2] < -1e-9 else np.inf
    axis_dist = float(axis_dist) if axis_dist > 0 else np.inf

    z_base = ray_z * depth + t[2]
    if config.table_removal == "threshold":
        z_cut = max(config.table_height_m + config.height_threshold_m, float(lo[2]))
    else:
        z_cut = max(config.table_height_m - config.plane_band_m, float(lo[2]))
    keep = valid & (z_base > z_cut) & (z_base <= float(hi[2]))
    idx = np.flatnonzero(keep)
    v, u = np.divmod(idx, w)
    z = depth.ravel()[idx].astype(float)
    xr, yr = xn[u].astype(float), yn[v].astype(float)
    x = (r[0][0] * xr + r[0][1] * yr + r[0][2]) * z + t[0]
    y = (r[1][0] * xr + r[1][1] * yr + r[1][2]) * z + t[1]
    zb = z_base.ravel()[idx].astype(float)
    inside = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
    pts = np.column_stack([x[inside], y[inside], zb[inside]])
    if config.table_removal == "plane":
        pts = pts[_height_above_plane(pts, config) > config.height_threshold_m]
    voxel_points, voxel_of_point, counts = voxelise(pts, config.voxel_size_m, lo)
    blind_blob = _largest_blind_region(facing & ~not_near, config.max_blind_blob_fraction)
    n_depth = int(np.count_nonzero(depth > 0))
    return Cloud(pts, voxel_points, voxel_of_point, counts, valid_fraction, axis_dist, blind_blob,
                 n_facing / depth.size, n_behind / n_depth if n_depth else 0.0)


def _table_facing(
    ray_z: Float32Array, xn: Float32Array, yn: Float32Array, r: list[list[float]], t: list[float], lo: FloatArray,
    hi: FloatArray, config: PerceptionConfig,
) -> BoolArray:
    """(H, W) bool: the pixels whose ray meets the table plane inside the crop's x-y footprint, no farther along
    the optical axis than the maximum range. ``ray_z``: the base-frame z of each pixel's ray per metre of depth."""
    height = config.table_height_m - t[2]
    if height >= 0:
        return np.zeros(ray_z.shape, dtype=bool)  # the camera is at or below the table top
    # Rays that miss the table, or meet it beyond the range, get an infinite depth; inf x 0 is nan, and nan
    # compares False, so they drop out of the footprint test.
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(ray_z < 0, np.float32(height) / ray_z, np.float32(np.inf))
        d[d > config.max_depth_m] = np.inf
        x = (r[0][0] * xn[None, :] + r[0][1] * yn[:, None] + r[0][2]) * d + t[0]
        y = (r[1][0] * xn[None, :] + r[1][1] * yn[:, None] + r[1][2]) * d + t[1]
        inside: BoolArray = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
        return inside


def _behind_depth_steps(
    depth: Float32Array, max_step: float, xn: Float32Array, yn: Float32Array, r: list[list[float]]
) -> BoolArray:
    """(H, W) bool: the farther pixel of every pair of neighbours (left-right, up-down) that both read a depth
    and whose points lie more than ``max_step`` metres apart horizontally along the line of sight.

    Such a step is a depth edge (an object's silhouette against what lies behind it; on a real sensor the
    flying pixels in it) or a surface seen at grazing incidence along a near-level line of sight (a box's side
    face seen edge-on, a top face from just above it), whose samples lie more than ``max_step`` apart: on the
    footprint grid they form separate thin columns or rows that would count as objects, and on a real sensor
    their depth is the least reliable. Only the horizontal part of the step counts: from above, a side face's
    samples stack in the same footprint cells and harm nothing. The nearer pixel of each pair stays, so an
    object keeps its silhouette and a grazing face its first sample. ``xn``, ``yn``: the normalised image
    coordinates of the columns and rows; ``r``: the camera's rotation in the base frame.
    """
    hx = r[0][0] * xn[None, :] + r[0][1] * yn[:, None] + r[0][2]
    hy = r[1][0] * xn[None, :] + r[1][1] * yn[:, None] + r[1][2]
    # The depth change that moves a point max_step horizontally along its ray.
    limit = np.float32(max_step) / np.maximum(np.sqrt(hx * hx + hy * hy), np.float32(1e-3))
    out = np.zeros(depth.shape, dtype=bool)
    for a, b, lim, a_out, b_out in (
        (depth[:, :-1], depth[:, 1:], limit[:, 1:], out[:, :-1], out[:, 1:]),
        (depth[:-1], depth[1:], limit[1:], out[:-1], out[1:]),
    ):
        jump = b - a
        both = (a > 0) & (b > 0)
        b_out |= both & (jump > lim)
        a_out |= both & (jump < -lim)
    return out


def _largest_blind_region(blind: BoolArray, gate: float) -> float:
    """Share of the image covered by the largest 8-connected region of ``blind`` pixels that does not touch the
    border (0 when all blind pixels together cover at most ``gate``)."""
    if np.count_nonzero(blind) <= gate * blind.size:
        return 0.0
    labels, n = ndimage.label(blind, structure=np.ones((3, 3), dtype=bool))
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    on_border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    sizes[on_border] = 0
    return float(sizes.max()) / blind.size


def _intent_inside_minimum_range(frame: RGBDFrame, intents: tuple[Intent, ...], min_depth_m: float) -> float | None:
    """The camera-frame depth (m) of the nearest part of a previous intent seen nearer than ``min_depth_m``, or
    None.

    An intent's body is the box of its cluster's points (``Intent.lower`` to ``lower + extent``, up to its
    ``top_height``); without ``lower``, its position raised to its top. The box is sampled on a 3 x 3 x 3 grid
    (corners, edge and face centres, centre): from above, the nearest samples are its top face; from the front,
    its front face.
    """
    if not intents:
        return None
    grid = np.array([(a, b, c) for a in (0.0, 0.5, 1.0) for b in (0.0, 0.5, 1.0) for c in (0.0, 0.5, 1.0)])
    samples = []
    for i in intents:
        if i.lower is None:
            samples.append(np.array([[i.position[0], i.position[1], max(i.top_height, i.position[2])]]))
            continue
        low = np.asarray(i.lower, dtype=float)
        high = low + np.asarray(i.extent, dtype=float)
        high[2] = max(high[2], i.top_height)
        samples.append(low + grid * (high - low))
    pts = np.concatenate(samples)
    camera_T_base = np.linalg.inv(np.asarray(frame.base_T_camera, dtype=float))
    p = pts @ camera_T_base[:3, :3].T + camera_T_base[:3, 3]
    k = frame.intrinsics
    p = p[p[:, 2] > 1e-6]
    if not len(p):
        return None
    u = k.fx * p[:, 0] / p[:, 2] + k.cx
    v = k.fy * p[:, 1] / p[:, 2] + k.cy
    near = (p[:, 2] < min_depth_m) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    return float(p[near, 2].min()) if near.any() else None


def fit_table_plane(points: FloatArray, table_height: float, band: float, iterations: int = 10) -> FloatArray:
    """Coefficients (a, b, c) of the table plane z = a x + b y + c (base frame, metres) under ``points`` (N, 3).

    Least squares on the points within ``band`` of ``table_height``, refitted up to ``iterations`` times (until the
    inliers stop changing) on the points whose residual is within 2.5 robust sigmas (1.4826 x the median absolute
    residual; the cut at least 2 mm): object bases inside the band lie a centimetre or more above the table, and
    would otherwise tilt and lift the fit.
    With fewer than 3 points in the band, the horizontal plane at ``table_height``.
    """
    near = np.abs(points[:, 2] - table_height) <= band
    if np.count_nonzero(near) < 3:
        return np.array([0.0, 0.0, table_height])
    cand = points[near]
    design = np.column_stack([cand[:, 0], cand[:, 1], np.ones(len(cand))])
    inliers = np.ones(len(cand), dtype=bool)
    coef = np.array([0.0, 0.0, table_height])
    for _ in range(iterations + 1):
        coef = np.linalg.lstsq(design[inliers], cand[inliers, 2], rcond=None)[0]
        resid = cand[:, 2] - design @ coef
        sigma = max(1.4826 * float(np.median(np.abs(resid[inliers]))), 0.002 / 2.5)
        new_inliers = np.abs(resid) <= 2.5 * sigma
        if np.count_nonzero(new_inliers) < 3 or np.array_equal(new_inliers, inliers):
            break
        inliers = new_inliers
    return coef


def _height_above_plane(points: FloatArray, config: PerceptionConfig) -> FloatArray:
    """Signed height (m) of ``points`` above the table plane fitted to them (``fit_table_plane``)."""
    a, b, c = fit_table_plane(points, config.table_height_m, config.plane_band_m)
    height: FloatArray = points[:, 2] - (a * points[:, 0] + b * points[:, 1] + c)
    return height


def voxelise(points: FloatArray, voxel_size: float, origin: FloatArray) -> tuple[FloatArray, IndexArray, IndexArray]:
    """Mean point per occupied ``voxel_size`` cube of a grid anchored at ``origin`` (base frame, metres).

    Returns (voxel_points (V, 3), voxel_of_point (N,), counts (V,)); voxels in increasing linear-index order
    (x fastest, then y, then z, over the points' bounding grid).
    """
    n = len(points)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    keys = np.floor((points - origin) * (1.0 / voxel_size)).astype(np.int64)
    kmin = keys.min(axis=0)
    dims = keys.max(axis=0) - kmin + 1
    lin = (keys[:, 0] - kmin[0]) + dims[0] * ((keys[:, 1] - kmin[1]) + dims[1] * (keys[:, 2] - kmin[2]))
    n_cells = int(dims[0] * dims[1] * dims[2])
    if n_cells <= 8 * n + 4096:
        # Small bounding grid: counting sort by bincount is linear and beats np.unique's sort.
        counts_all = np.bincount(lin, minlength=n_cells)
        occupied = np.flatnonzero(counts_all)
        lookup = np.empty(n_cells, dtype=np.intp)
        lookup[occupied] = np.arange(len(occupied))
        inverse = lookup[lin]
        counts = counts_all[occupied]
    else:
        _, inverse, counts = np.unique(lin, return_inverse=True, return_counts=True)
        inverse = inverse.ravel()
    n_vox = len(counts)
    sums = np.empty((n_vox, 3))
    for a in range(3):
        sums[:, a] = np.bincount(inverse, weights=points[:, a], minlength=n_vox)
    return sums / counts[:, None], inverse, counts


def kmeans_start(
    voxels: FloatArray, k: int, components: Components | None, config: PerceptionConfig
) -> tuple[FloatArray, FloatArray]:
    """What k-means clusters and where it starts: (x (V, 3), init (k, 3)), metres, z scaled.

    voxels: (V, 3) the voxels to cluster (V >= k), base frame. x is them with z scaled by
    ``config.kmeans_height_weight`` (0: the footprint). init: the counter's component centroids (scaled alike)
    when it gives k of them, else scikit-learn's k-means++ seeded with ``config.seed``.
    """
    scale = np.array([1.0, 1.0, config.kmeans_height_weight])
    x = voxels * scale
    if components is not None and len(components.centroids) == k:
        return x, components.centroids * scale
    from sklearn.cluster import kmeans_plusplus  # scikit-learn takes a second or two to import: only when used

    init, _ = kmeans_plusplus(x, k, random_state=config.seed)
    return x, np.asarray(init, dtype=np.float64)


def kmeans_labels(x: FloatArray, init: FloatArray, max_iter: int = 300, tol: float = 1e-4) -> IndexArray:
    """(N,) the cluster (0..k-1) of each point of ``x`` (N, D): scikit-learn's ``KMeans`` from the centres ``init``.

    ``KMeans(k, init=init, n_init=1, max_iter, tol, algorithm="lloyd")`` on one thread: its OpenMP threads add
    their chunks' sums in the order they finish, which can change a centre's last bits from run to run; one
    thread keeps perception's result the same for the same frame. A cluster left empty (fewer distinct points
    than k) is fine: perception skips it, so scikit-learn's warning about it is silenced.
    ``benchmarks/bench_perception_libs.py`` times it against the hand-written Lloyd iteration it replaced, on
    perception's own problems (150-900 voxels, k up to 4): the same labels, about 0.6 ms a call against 0.16 ms
    (a loaded machine): a few per cent of a frame, which takes 4-8 ms against the 15 ms target of
    ``benchmarks/bench_perception.py``.
    """
    if len(x) < len(init):
        raise ValueError(f"kmeans_labels: {len(x)} points for {len(init)} clusters")
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning

    model = KMeans(n_clusters=len(init), init=init, n_init=1, max_iter=max_iter, tol=tol, algorithm="lloyd")
    # scikit-learn reads the OpenMP limit when it fits.
    with warnings.catch_warnings(), _threadpools().limit(limits=1, user_api="openmp"):
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(x)
    return np.asarray(model.labels_, dtype=np.intp)


@functools.cache
def _threadpools() -> ThreadpoolController:
    """The thread pools of the loaded native libraries (scanning them takes milliseconds: once)."""
    import sklearn.cluster  # noqa: F401 - loads the OpenMP runtime the controller must see
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def perceive(
    frame: RGBDFrame,
    config: PerceptionConfig,
    counter: ObjectCounter,
    previous: IntentSet | None = None,
) -> IntentSet:
    """The intents seen in ``frame``, or ``previous`` carried over, frozen, when it cannot see.

    frame: an RGB-D frame (depth metres, 0 invalid; ``base_T_camera`` 4x4). config: see ``PerceptionConfig``.
    counter: gives k (``GeometricCounter`` by default in VOSA). previous: the last set, returned (frozen) when
    this frame is too close to see or has fewer voxels than k (None: an empty set). The result's ``time`` is the
    frame's; positions are base frame, metres. See the module docstring for the freezing rules.
    """
    carried = previous.intents if previous is not None else ()

    def frozen(reason: str, count: int | None = None) -> IntentSet:
        return IntentSet(intents=carried, frozen=True, reason=reason, count=count, time=frame.time)

    cloud = above_table_cloud(frame, config)
    if cloud.axis_table_distance_m < config.min_depth_m:
        return frozen(f"camera too close: its optical axis meets the table at {cloud.axis_table_distance_m:.3f} m, "
                      f"under the {config.min_depth_m:.2f} m minimum range")
    near_intent = _intent_inside_minimum_range(frame, carried, config.min_depth_m)
    if near_intent is not None:
        return frozen(f"camera too close: a known object is {near_intent:.3f} m away, under the "
                      f"{config.min_depth_m:.2f} m minimum range")
    if cloud.view_fraction < config.min_view_fraction:
        return frozen(f"camera looks away: only {cloud.view_fraction:.0%} of the image faces the table inside the "
                      f"workspace (need {config.min_view_fraction:.0%})")
    if cloud.blind_blob_fraction > config.max_blind_blob_fraction:
        return frozen(f"camera too close: a region of {cloud.blind_blob_fraction:.0%} of the image reads under the "
                      f"{config.min_depth_m:.2f} m minimum range (an object inside it)")
    if cloud.valid_fraction < config.min_valid_fraction:
        return frozen(f"camera too close or blind: only {cloud.valid_fraction:.0%} of the pixels facing the table "
                      f"have depth of at least {config.min_depth_m:.2f} m (need {config.min_valid_fraction:.0%})")

    voxels = cloud.voxel_points
    components: Components | None = None
    if isinstance(counter, LabellingCounter):
        components = counter.components(voxels, config)
        k = components.count
    else:
        k = int(counter.count(voxels, frame, config))
    if k < 0:
        raise ValueError(f"perceive: the counter returned k = {k}")
    if k == 0:
        return IntentSet(intents=(), frozen=False, reason="no objects above the table", count=0, time=frame.time)

    voxel_ids = np.arange(len(voxels))
    if components is not None:
        # Voxels in components too small to count are noise or slivers; they must not pull any centroid.
        voxel_ids = voxel_ids[components.labels >= 0]
    if len(voxel_ids) < k:
        return frozen(f"{len(voxel_ids)} voxels for {k} objects", count=k)
    x, init = kmeans_start(voxels[voxel_ids], k, components, config)
    labels = kmeans_labels(x, init, max_iter=config.kmeans_max_iter, tol=config.kmeans_tol)

    voxel_label = np.full(len(voxels), -1, dtype=np.intp)
    voxel_label[voxel_ids] = labels
    point_label = voxel_label[cloud.voxel_of_point]
    offset = np.asarray(config.intent_offset_m, dtype=float)
    intents = []
    for c in range(k):
        members = cloud.points[point_label == c]
        if len(members) == 0:
            continue
        lower = members.min(axis=0)
        intents.append(Intent(
            position=members.mean(axis=0) + offset,
            point_count=len(members),
            extent=members.max(axis=0) - lower,
            top_height=float(members[:, 2].max()),
            lower=lower,
        ))
    intents.sort(key=lambda i: (float(i.position[0]), float(i.position[1])))
    return IntentSet(intents=tuple(intents), frozen=False, reason="", count=k, time=frame.time)
