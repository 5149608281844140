"""Ray-cast RGB-D frames of upright boxes and cylinders standing on a table (tests, demo, benchmarks).

The scene, in the robot's base frame (metres, z up): a table top, the plane z = ``table_height``, bounded by a
rectangle in x-y; a floor ``floor_height`` below it and a wall at x = ``wall_x`` behind it, so a camera that
looks past the table sees background that perception has to remove (``wall_x`` None: nothing there, the sky,
whose pixels read 0). Objects stand upright on the table: boxes (any yaw about z) and cylinders. Cameras look
from anywhere: ``look_at`` aims one at a point (from above, as a top-down wrist camera), ``level_pose`` points
one forward (the authors' wrist camera at their sensing pose, seeing the objects from the front).

Every pixel's ray is intersected analytically with every surface (planes, slabs for boxes, a quadratic for the
cylinder side) in vectorised numpy, on the pixels inside each object's projected bounding rectangle only. The
depth written is the z coordinate in the camera frame (OpenCV axes: x right, y down, z forward), as an aligned
RealSense depth image gives it, 0 where invalid.

The depth model (``DepthModel``) is D435i-like: Gaussian noise along the ray with standard deviation
``noise_coefficient * z**2`` (stereo depth error grows with the square of the distance; 0.001 m at 1 m,
0.004 m at 2 m, the order of the D435i's RMS error), a random fraction of pixels dropped to 0, and 0 below the
minimum range (0.28 m) and beyond the maximum range.

Segmentation ids: object ``i`` of the scene gets id ``i + 1``; the table is ``TABLE_ID`` (0); floor, wall and
pixels that hit nothing are ``BACKGROUND_ID`` (-1). The segmentation is ground truth: a dropped depth pixel
keeps its id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vosa.arrays import Float32Array, FloatArray, IdImage
from vosa.camera import CameraIntrinsics, RGBDFrame, invert_transform, make_transform, transform_points

TABLE_ID = 0
BACKGROUND_ID = -1

WOOD_RGB = (150, 111, 70)
FLOOR_RGB = (85, 85, 90)
WALL_RGB = (120, 124, 132)

# Bright, distinct colours: each has a channel well above 180 even when shaded (factor >= 0.8), so the
# authors' colour filter (any channel >= 180) keeps them, and none is close to the wood, floor or wall.
OBJECT_PALETTE: tuple[tuple[int, int, int], ...] = (
    (235, 50, 45),
    (40, 225, 70),
    (45, 95, 250),
    (245, 225, 40),
    (235, 60, 220),
    (40, 230, 235),
    (250, 150, 30),
    (245, 245, 245),
)

# Internal surface ids of the background planes (negative indices into the palette); reported as BACKGROUND_ID.
_FLOOR_SURFACE = -2
_WALL_SURFACE = -3

_LIGHT_DIR = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])  # towards the light, base frame


@dataclass(frozen=True)
class Box:
    """An upright box standing on the table.

    center_xy: (x, y) metres, base frame, centre of its footprint. size: (sx, sy, height) metres along its own
    axes. yaw: radians about the base z axis. color: RGB 0-255.
    """

    center_xy: tuple[float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0
    color: tuple[int, int, int] = (235, 50, 45)

    @property
    def height(self) -> float:
        return float(self.size[2])

    @property
    def footprint_radius(self) -> float:
        """Radius of the circle around the footprint, metres."""
        return float(np.hypot(self.size[0], self.size[1]) / 2.0)


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder standing on the table: centre of its base (x, y), radius and height in metres."""

    center_xy: tuple[float, float]
    radius: float
    height: float
    color: tuple[int, int, int] = (40, 225, 70)

    @property
    def footprint_radius(self) -> float:
        return float(self.radius)


SceneObject = Box | Cylinder


@dataclass(frozen=True)
class TableScene:
    """Objects on a table, base frame, metres.

    The table top is z = ``table_height`` over x in ``table_x``, y in ``table_y``; the floor z = ``floor_height``;
    a wall x = ``wall_x`` facing the robot (None: no wall).
    """

    objects: tuple[SceneObject, ...] = ()
    table_height: float = 0.0
    table_x: tuple[float, float] = (-0.3, 1.1)
    table_y: tuple[float, float] = (-0.8, 0.8)
    floor_height: float = -0.75
    wall_x: float | None = 2.2

    def object_top(self, index: int) -> float:
        """Height of object ``index``'s top face, metres."""
        return self.table_height + float(self.objects[index].height)


@dataclass(frozen=True)
class DepthModel:
    """How the simulated sensor corrupts depth.

    noise_coefficient: sigma = noise_coefficient * z**2, metres (z in metres). dropout_fraction: share of
    pixels set to 0 at random. min_range_m / max_range_m: depths outside read 0, as on the D435i.
    """

    noise_coefficient: float = 0.001
    dropout_fraction: float = 0.01
    min_range_m: float = 0.28
    max_range_m: float = 10.0

    @classmethod
    def ideal(cls) -> DepthModel:
        """Exact depth everywhere (no noise, no dropouts, no range limits): the ground truth."""
        return cls(noise_coefficient=0.0, dropout_fraction=0.0, min_range_m=0.0, max_range_m=np.inf)


def look_at(
    eye: FloatArray | tuple[float, float, float],
    target: FloatArray | tuple[float, float, float],
    up: FloatArray | tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> FloatArray:
    """``base_T_camera`` (4x4) of a camera at ``eye`` looking at ``target`` (base frame, metres).

    OpenCV axes: z along the line of sight, x to the image's right, y down the image; ``up`` (base frame) points
    to the top of the image. When the line of sight is parallel to ``up`` (looking straight down with the default),
    the base x axis is used as "up" instead, so the image top faces away from the robot.
    """
    eye_v = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye_v
    norm = np.linalg.norm(z)
    if norm < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z /= norm
    up_v = np.asarray(up, dtype=float)
    x = np.cross(z, up_v)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye_v)


def level_pose(
    eye: FloatArray | tuple[float, float, float], yaw: float = 0.0, pitch_down: float = 0.0
) -> FloatArray:
    """``base_T_camera`` (4x4) of a camera at ``eye`` (base frame, metres) looking forward: its line of sight
    points along ``yaw`` (radians about the base z axis from +x, positive toward +y), tilted ``pitch_down``
    radians below the horizontal; image up is the side of base +z, image right the side of -y at yaw 0.

    The wrist camera's view from the authors' sensing pose: the tool level and pointing along base +x, the
    camera on it looking along the tool axis, so it sees the objects on the table from the front and side.
    """
    if not -np.pi / 2 < pitch_down < np.pi / 2:
        raise ValueError(f"level_pose: pitch_down must be within (-pi/2, pi/2) rad, got {pitch_down}")
    direction = np.array([np.cos(yaw) * np.cos(pitch_down), np.sin(yaw) * np.cos(pitch_down), -np.sin(pitch_down)])
    return look_at(eye, np.asarray(eye, dtype=float) + direction)


def random_scene(
    rng: np.random.Generator,
    n_objects: int | None = None,
    *,
    region_x: tuple[float, float] = (0.50, 0.80),
    region_y: tuple[float, float] = (0.15, 0.55),
    min_gap: float = 0.03,
    table_height: float = 0.0,
    max_tries: int = 2000,
) -> TableScene:
    """A random scene of 1-6 non-overlapping upright objects on the table.

    n_objects: how many (None: drawn from 1-6). Footprint centres fall in ``region_x`` x ``region_y`` (metres,
    base frame); any two objects' footprint circles are at least ``min_gap`` metres apart, so their surfaces are
    too. Boxes are 4-8 cm a side and 6-18 cm tall; cylinders 2.5-4.5 cm in radius and 8-20 cm tall. Colours are
    distinct, drawn from ``OBJECT_PALETTE``. Deterministic for a given ``rng`` state.
    """
    n = int(rng.integers(1, 7)) if n_objects is None else int(n_objects)
    if not 0 <= n <= len(OBJECT_PALETTE):
        raise ValueError(f"random_scene: n_objects must be 0-{len(OBJECT_PALETTE)}, got {n}")
    colours = rng.permutation(len(OBJECT_PALETTE))[:n]
    objects: list[SceneObject] = []
    for i in range(n):
        colour = OBJECT_PALETTE[int(colours[i])]
        for _ in range(max_tries):
            if rng.random() < 0.5:
                candidate: SceneObject = Box(
                    center_xy=(0.0, 0.0),
                    size=(
                        float(rng.uniform(0.04, 0.08)),
                        float(rng.uniform(0.04, 0.08)),
                        float(rng.uniform(0.06, 0.18)),
                    ),
                    yaw=float(rng.uniform(-np.pi, np.pi)),
                    color=colour,
                )
            else:
                candidate = Cylinder(
                    center_xy=(0.0, 0.0),
                    radius=float(rng.uniform(0.025, 0.045)),
                    height=float(rng.uniform(0.08, 0.20)),
                    color=colour,
                )
            r = candidate.footprint_radius
            if region_x[1] - region_x[0] < 2 * r or region_y[1] - region_y[0] < 2 * r:
                continue
            cx = float(rng.uniform(region_x[0] + r, region_x[1] - r))
            cy = float(rng.uniform(region_y[0] + r, region_y[1] - r))
            if all(
                np.hypot(cx - o.center_xy[0], cy - o.center_xy[1]) >= r + o.footprint_radius + min_gap for o in objects
            ):
                objects.append(_moved(candidate, (cx, cy)))
                break
        else:
            raise ValueError(f"random_scene: could not place {n} objects {min_gap} m apart in the region")
    return TableScene(objects=tuple(objects), table_height=table_height)


def _moved(obj: SceneObject, center_xy: tuple[float, float]) -> SceneObject:
    if isinstance(obj, Box):
        return Box(center_xy=center_xy, size=obj.size, yaw=obj.yaw, color=obj.color)
    return Cylinder(center_xy=center_xy, radius=obj.radius, height=obj.height, color=obj.color)


@dataclass
class _Buffers:
    """Per-pixel nearest hit so far: ray parameter (= camera depth), surface id and shading factor."""

    t: FloatArray
    ids: IdImage
    shade: Float32Array

    def write(self, sl: tuple[slice, slice], t_hit: FloatArray, surface_id: int, shade: FloatArray) -> None:
        closer = t_hit < self.t[sl]
        self.t[sl][closer] = t_hit[closer]
        self.ids[sl][closer] = surface_id
        self.shade[sl][closer] = shade[closer] if np.ndim(shade) else shade


def render(
    scene: TableScene,
    intrinsics: CameraIntrinsics,
    base_T_camera: FloatArray,
    *,
    depth_model: DepthModel | None = None,
    rng: np.random.Generator | None = None,
    time: float = 0.0,
) -> RGBDFrame:
    """Ray-cast one aligned RGB-D frame of ``scene`` seen from ``base_T_camera`` (4x4, OpenCV camera axes).

    depth_model: how depth is corrupted (None: ``DepthModel()``, D435i-like; ``DepthModel.ideal()`` for exact
    depth). rng: the noise and dropout generator (None: seeded with 0, so a call is reproducible).
    Returns an ``RGBDFrame`` with rgb (H, W, 3) uint8, depth (H, W) float32 metres (0 invalid), the
    segmentation (H, W) int32 (see the module docstring for ids) and ``time`` in seconds.
    """
    model = DepthModel() if depth_model is None else depth_model
    gen = np.random.default_rng(0) if rng is None else rng
    h, w = intrinsics.height, intrinsics.width
    pose = np.asarray(base_T_camera, dtype=float)
    rot, origin = pose[:3, :3], pose[:3, 3]
    xn = (np.arange(w) - intrinsics.cx) / intrinsics.fx
    yn = (np.arange(h) - intrinsics.cy) / intrinsics.fy
    # Ray directions in the base frame, scaled so that the ray parameter t is the camera-frame depth z. float32
    # halves the memory traffic of every per-pixel operation; its 1e-7 relative error is far below the noise.
    dx, dy, dz = (
        (rot[a, 0] * xn[None, :] + rot[a, 1] * yn[:, None] + rot[a, 2]).astype(np.float32) for a in range(3)
    )
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # The background is the table top where a ray meets it, else the nearer of the floor and the wall; the
        # planes are lit from the fixed light, so each has one shading factor.
        t_table = (scene.table_height - origin[2]) / dz
        px, py = origin[0] + t_table * dx, origin[1] + t_table * dy
        on_table = (
            (t_table > 0)
            & (px >= scene.table_x[0])
            & (px <= scene.table_x[1])
            & (py >= scene.table_y[0])
            & (py <= scene.table_y[1])
            & (origin[2] > scene.table_height)
        )
        t_floor = (scene.floor_height - origin[2]) / dz
        t_floor = np.where(t_floor > 0, t_floor, np.inf)
        ids = np.where(on_table, TABLE_ID, _FLOOR_SURFACE).astype(np.int32)
        t = np.where(on_table, t_table, t_floor)
        if scene.wall_x is not None:
            t_wall = (scene.wall_x - origin[0]) / dx
            wall = ~on_table & (t_wall > 0) & (t_wall < t)
            t = np.where(wall, t_wall, t)
            ids[wall] = _WALL_SURFACE
        shade_of = np.array([0.55 + 0.45 * _LIGHT_DIR[2], 0.8 * (0.55 + 0.45 * _LIGHT_DIR[2]), 0.7])
        shade = shade_of.astype(np.float32)[np.where(ids == TABLE_ID, 0, np.where(ids == _FLOOR_SURFACE, 1, 2))]
        buf = _Buffers(t=t, ids=ids, shade=shade)

        for i, obj in enumerate(scene.objects):
            sl = _pixel_window(obj, scene.table_height, intrinsics, pose)
            if sl is None:
                continue
            d = (dx[sl], dy[sl], dz[sl])
            if isinstance(obj, Box):
                t_hit, normal = _hit_box(obj, scene.table_height, origin, d)
            else:
                t_hit, normal = _hit_cylinder(obj, scene.table_height, origin, d)
            shade = 0.8 + 0.2 * np.clip(normal @ _LIGHT_DIR, 0.0, 1.0)
            buf.write(sl, t_hit, i + 1, shade)

    hit = np.isfinite(buf.t)
    palette = np.zeros((len(scene.objects) + 4, 3))
    palette[0] = WOOD_RGB
    for i, obj in enumerate(scene.objects):
        palette[i + 1] = obj.color
    palette[_WALL_SURFACE] = WALL_RGB
    palette[_FLOOR_SURFACE] = FLOOR_RGB
    rgb = palette.astype(np.float32)[buf.ids] * buf.shade[..., None]
    rgb[~hit] = 0.0
    segmentation = np.where(buf.ids >= 0, buf.ids, BACKGROUND_ID).astype(np.int32)

    depth = np.where(hit, buf.t, 0.0)
    if model.noise_coefficient > 0:
        depth = depth + gen.standard_normal((h, w), dtype=np.float32) * (model.noise_coefficient * depth * depth)
    if model.dropout_fraction > 0:
        depth[gen.random((h, w), dtype=np.float32) < model.dropout_fraction] = 0.0
    depth[(depth < model.min_range_m) | (depth > model.max_range_m) | ~hit] = 0.0
    return RGBDFrame(
        rgb=np.clip(np.rint(rgb), 0, 255).astype(np.uint8),
        depth=depth.astype(np.float32),
        intrinsics=intrinsics,
        base_T_camera=pose.copy(),
        time=float(time),
        segmentation=segmentation,
    )


def _pixel_window(
    obj: SceneObject, table_height: float, intrinsics: CameraIntrinsics, base_T_camera: FloatArray
) -> tuple[slice, slice] | None:
    """The image rectangle that can see ``obj`` (its bounding box projected), or None when it is out of view."""
    r = obj.footprint_radius
    cx, cy = obj.center_xy
    corners = np.array(
        [[cx + sx * r, cy + sy * r, table_height + sz * obj.height]
         for sx in (-1, 1) for sy in (-1, 1) for sz in (0, 1)]
    )
    cam = transform_points(invert_transform(base_T_camera), corners)
    if np.all(cam[:, 2] <= 1e-6):
        return None
    if np.any(cam[:, 2] <= 1e-6):
        # Part of the box is behind the camera: its projection is unbounded, so test every pixel.
        return (slice(0, intrinsics.height), slice(0, intrinsics.width))
    u = intrinsics.fx * cam[:, 0] / cam[:, 2] + intrinsics.cx
    v = intrinsics.fy * cam[:, 1] / cam[:, 2] + intrinsics.cy
    u0, u1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, intrinsics.width)
    v0, v1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, intrinsics.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return (slice(v0, v1), slice(u0, u1))


def _hit_box(
    box: Box, table_height: float, origin: FloatArray, d: tuple[FloatArray, FloatArray, FloatArray]
) -> tuple[FloatArray, FloatArray]:
    """Slab test of rays origin + t d against the upright box: t of the entry point (inf: miss), unit normals."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    ox, oy = origin[0] - box.center_xy[0], origin[1] - box.center_xy[1]
    # Ray in the box's own axes (rotated by -yaw about z).
    o_local = (c * ox + s * oy, -s * ox + c * oy, origin[2])
    d_local = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
    lows = (-box.size[0] / 2, -box.size[1] / 2, table_height)
    highs = (box.size[0] / 2, box.size[1] / 2, table_height + box.size[2])
    t_near = np.full(d[0].shape, -np.inf, dtype=d[0].dtype)
    t_far = np.full(d[0].shape, np.inf, dtype=d[0].dtype)
    near_axis = np.zeros(d[0].shape, dtype=np.intp)
    for axis in range(3):
        da = np.where(np.abs(d_local[axis]) < 1e-12, 1e-12, d_local[axis])
        t1 = (lows[axis] - o_local[axis]) / da
        t2 = (highs[axis] - o_local[axis]) / da
        t_lo, t_hi = np.minimum(t1, t2), np.maximum(t1, t2)
        later = t_lo > t_near
        near_axis[later] = axis
        t_near = np.where(later, t_lo, t_near)
        t_far = np.minimum(t_far, t_hi)
    hit = (t_near <= t_far) & (t_near > 0)
    # The entry face's normal points against the ray along the axis that entered last.
    normal_local = np.zeros((*d[0].shape, 3))
    for axis in range(3):
        sel = near_axis == axis
        normal_local[sel, axis] = -np.sign(d_local[axis][sel])
    normal = np.stack(
        [c * normal_local[..., 0] - s * normal_local[..., 1], s * normal_local[..., 0] + c * normal_local[..., 1],
         normal_local[..., 2]],
        axis=-1,
    )
    return np.where(hit, t_near, np.inf), normal


def _hit_cylinder(
    cyl: Cylinder, table_height: float, origin: FloatArray, d: tuple[FloatArray, FloatArray, FloatArray]
) -> tuple[FloatArray, FloatArray]:
    """Rays against the upright cylinder's side (a quadratic in t) and top cap: t of the first hit, normals."""
    ox, oy = origin[0] - cyl.center_xy[0], origin[1] - cyl.center_xy[1]
    top = table_height + cyl.height
    a = d[0] * d[0] + d[1] * d[1]
    b = 2.0 * (ox * d[0] + oy * d[1])
    cc = ox * ox + oy * oy - cyl.radius**2
    disc = b * b - 4.0 * a * cc
    root = np.sqrt(np.maximum(disc, 0.0))
    t_side = (-b - root) / np.where(a > 1e-12, 2.0 * a, np.inf)
    z_side = origin[2] + t_side * d[2]
    side_ok = (disc >= 0) & (a > 1e-12) & (t_side > 0) & (z_side >= table_height) & (z_side <= top)
    t_cap = (top - origin[2]) / np.where(np.abs(d[2]) < 1e-12, 1e-12, d[2])
    cap_x, cap_y = ox + t_cap * d[0], oy + t_cap * d[1]
    cap_ok = (t_cap > 0) & (cap_x * cap_x + cap_y * cap_y <= cyl.radius**2) & (origin[2] > top)
    t_side = np.where(side_ok, t_side, np.inf)
    t_cap = np.where(cap_ok, t_cap, np.inf)
    use_cap = t_cap < t_side
    normal = np.zeros((*d[0].shape, 3))
    normal[..., 0] = (ox + t_side * d[0]) / cyl.radius
    normal[..., 1] = (oy + t_side * d[1]) / cyl.radius
    normal[use_cap] = (0.0, 0.0, 1.0)
    normal[~np.isfinite(normal)] = 0.0
    return np.minimum(t_side, t_cap), normal


def object_points(frame: RGBDFrame, object_id: int) -> FloatArray:
    """(N, 3) base-frame points (metres) of the pixels whose segmentation is ``object_id`` and depth is valid."""
    if frame.segmentation is None:
        raise ValueError("object_points: the frame has no segmentation")
    v, u = np.nonzero((frame.segmentation == object_id) & (frame.depth > 0))
    z = frame.depth[v, u].astype(float)
    k = frame.intrinsics
    cam = np.column_stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z])
    return transform_points(frame.base_T_camera, cam)


def visible_surface_centroid(frame: RGBDFrame, object_id: int, min_height: float) -> FloatArray | None:
    """Centroid (3,) of object ``object_id``'s visible surface as the camera samples it, base frame, metres.

    The mean of the base-frame points of the pixels that the segmentation gives to the object and that have a
    valid depth, above ``min_height`` (the part a table-removal threshold leaves). Pass a frame rendered with
    ``DepthModel.ideal()`` for the ground truth. None when no such pixel exists. This is the reference the
    perception tests and benchmark measure centroids against.
    """
    pts = object_points(frame, object_id)
    pts = pts[pts[:, 2] > min_height]
    return pts.mean(axis=0) if len(pts) else None
