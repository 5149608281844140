"""The participant's camera: the protocol's ``[viewer]`` as a pinhole camera pose and intrinsics.

Poses are ``base_T_camera`` 4x4 in OpenCV axes (x right, y down, z forward), the convention of
``study.worlds.sim_render``; units are metres and pixels.
"""

from __future__ import annotations

import math

import numpy as np

from study.protocol import Viewer
from study.worlds.sim_render import look_at
from vosa.camera import CameraIntrinsics

# Clipping planes of the participant's view (m): the table's near edge is about 0.9 m from the default eye,
# a room's far wall a few metres.
VIEW_NEAR_M = 0.05
VIEW_FAR_M = 8.0


def viewer_camera(viewer: Viewer, width: int, height: int) -> tuple[np.ndarray, CameraIntrinsics]:
    """The participant's camera for a ``width`` x ``height`` image: base_T_camera and intrinsics.

    The vertical field of view is ``viewer.fov_deg`` whatever the image's aspect; pixels are square.
    """
    focal = (height / 2.0) / math.tan(math.radians(viewer.fov_deg) / 2.0)
    intrinsics = CameraIntrinsics(width, height, focal, focal, width / 2.0, height / 2.0)
    return look_at(np.asarray(viewer.eye, float), np.asarray(viewer.target, float)), intrinsics


def scene_fraction(segmentation: np.ndarray, background: tuple[int, ...] = (-1,)) -> float:
    """Fraction of the image's pixels that show a body (segmentation ids not in ``background``)."""
    seg = np.asarray(segmentation)
    return float(np.mean(~np.isin(seg, background)))
