"""Pinhole camera model, RGB-D frames and rigid transforms.

Frames:
- camera frame: OpenCV convention, x right, y down, z forward along the optical axis (metres);
- base frame: the robot's base, z up (metres).
``base_T_camera`` is the 4x4 homogeneous transform taking camera-frame points to the base frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vosa.arrays import Float32Array, FloatArray, IdImage, RGBImage


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels; focal lengths and centre in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def d435i_color(cls, width: int = 640, height: int = 480) -> CameraIntrinsics:
        """The RealSense D435i colour stream (fx = fy = 615 px at 640x480), scaled to ``width`` x ``height``.

        Scaling keeps the field of view: 320x240 gives fx = fy = 307.5, cx = 160, cy = 120.
        """
        sx, sy = width / 640.0, height / 480.0
        return cls(width, height, 615.0 * sx, 615.0 * sy, 320.0 * sx, 240.0 * sy)

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        """The same camera at another resolution (same field of view)."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    @property
    def matrix(self) -> FloatArray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """One aligned colour + depth frame.

    rgb: (H, W, 3) uint8. depth: (H, W) float32 metres along the optical axis, 0 where invalid.
    base_T_camera: (4, 4) camera pose in the base frame. time: seconds on the world's clock.
    segmentation: (H, W) int object ids, simulation only, for tests and diagnostics; never used by VOSA.
    """

    rgb: RGBImage
    depth: Float32Array
    intrinsics: CameraIntrinsics
    base_T_camera: FloatArray
    time: float = 0.0
    segmentation: IdImage | None = field(default=None, repr=False)


def make_transform(rotation: FloatArray, translation: FloatArray) -> FloatArray:
    """The 4x4 homogeneous transform with 3x3 ``rotation`` and ``translation`` (metres)."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def invert_transform(t: FloatArray) -> FloatArray:
    """Inverse of a rigid 4x4 transform (R^T, -R^T p), exact for rotations."""
    inv = np.eye(4)
    r = t[:3, :3]
    inv[:3, :3] = r.T
    inv[:3, 3] = -r.T @ t[:3, 3]
    return inv


def transform_points(t: FloatArray, points: FloatArray) -> FloatArray:
    """Apply a 4x4 transform to (N, 3) points."""
    return points @ t[:3, :3].T + t[:3, 3]
