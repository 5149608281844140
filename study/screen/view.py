"""The participant's camera: the protocol's ``[viewer]`` as a pinhole camera pose and intrinsics.

Poses are ``base_T_camera`` 4x4 in OpenCV axes (x right, y down, z forward), the convention of
``study.worlds.sim_render``; units are metres and pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from study.protocol import Viewer
from study.worlds.sim_render import look_at
from vosa.camera import CameraIntrinsics

# Clipping planes of the participant's view (m): the table's near edge is about 0.9 m from the default eye,
# a room's far wall a few metres.
VIEW_NEAR_M = 0.05
VIEW_FAR_M = 8.0
# The task's region (m, base frame): the arm's base, every object, placement and fixture of the paper's tasks.
TASK_REGION_MIN = np.array([-0.1, -0.4, 0.0])
TASK_REGION_MAX = np.array([1.0, 0.6, 0.4])
MAX_TASK_BODY_M = 2.0  # a body larger than this across is the room (floor, walls), not the task
# Where the gripper works (m, base frame): from its start at the sensing pose (x 0.28) to the far placements,
# every object, placement and fixture of the paper's tasks; the main view frames all of it.
WORK_REGION_MIN = np.array([0.2, -0.4, 0.0])
WORK_REGION_MAX = np.array([1.0, 0.6, 0.4])


def viewer_camera(viewer: Viewer, width: int, height: int) -> tuple[np.ndarray, CameraIntrinsics]:
    """The participant's camera for a ``width`` x ``height`` image: base_T_camera and intrinsics.

    The vertical field of view is ``viewer.fov_deg`` whatever the image's aspect; pixels are square.
    """
    focal = (height / 2.0) / math.tan(math.radians(viewer.fov_deg) / 2.0)
    intrinsics = CameraIntrinsics(width, height, focal, focal, width / 2.0, height / 2.0)
    return look_at(np.asarray(viewer.eye, float), np.asarray(viewer.target, float)), intrinsics


def task_bodies(client: int) -> list[int]:
    """The bodies of the task in a PyBullet client: the arm, the table, the objects and the fixtures, i.e. every
    body whose bounding box has its centre above the task region (``TASK_REGION_MIN`` / ``MAX`` in x and y)
    and is at most ``MAX_TASK_BODY_M`` across; a room's walls and floor are not counted."""
    from study.worlds.sim_render import p

    bodies = []
    for i in range(p.getNumBodies(physicsClientId=client)):
        uid = p.getBodyUniqueId(i, physicsClientId=client)
        lo, hi = (np.asarray(v, float) for v in p.getAABB(uid, physicsClientId=client))
        for link in range(p.getNumJoints(uid, physicsClientId=client)):
            link_lo, link_hi = p.getAABB(uid, link, physicsClientId=client)
            lo, hi = np.minimum(lo, link_lo), np.maximum(hi, link_hi)
        centre = (lo + hi) / 2.0
        inside = np.all(centre[:2] >= TASK_REGION_MIN[:2]) and np.all(centre[:2] <= TASK_REGION_MAX[:2])
        if inside and float(np.max(hi - lo)) <= MAX_TASK_BODY_M:
            bodies.append(int(uid))
    return bodies


def scene_fraction(segmentation: np.ndarray, bodies: list[int]) -> float:
    """Fraction of an image's pixels that show one of ``bodies`` (segmentation: body ids, -1 background)."""
    return float(np.mean(np.isin(np.asarray(segmentation), bodies)))


@dataclass(frozen=True)
class InsetCamera:
    """A second view's camera: eye, target and the image's up (m, base frame), vertical field of view
    (degrees), clipping planes (m from the eye)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_deg: float
    near_m: float
    far_m: float


# The second views, at right angles to the main one. "top" looks straight down, forward (+x) up the image and
# left (+y) to the left, as the stick moves the gripper; from 20 m with a long lens, nearly orthographic, so
# the top of a can lies over its foot (from 1.5 m a 15 cm can's top, 25 cm off the axis, showed 3 cm further
# out than its foot, and the drop line's spot, on the table, looked centred under the can when it was 2.6 cm
# off). "side" looks from the arm's left (+y) across the objects, forward to the image's left (inside the room).
INSETS: dict[str, InsetCamera] = {
    "top": InsetCamera((0.60, 0.10, 20.0), (0.60, 0.10, 0.0), (1.0, 0.0, 0.0), 2.4, 18.0, 21.0),
    "side": InsetCamera((0.55, 1.55, 0.22), (0.55, 0.0, 0.12), (0.0, 0.0, 1.0), 36.0, VIEW_NEAR_M, VIEW_FAR_M),
}
INSET_NAMES = {"top": "from above", "side": "from the left"}


def inset_camera(kind: str, width: int, height: int) -> tuple[np.ndarray, CameraIntrinsics]:
    """The second view ``kind`` ("top" or "side", ``INSETS``) for a ``width`` x ``height`` image."""
    camera = INSETS[kind]
    focal = (height / 2.0) / math.tan(math.radians(camera.fov_deg) / 2.0)
    intrinsics = CameraIntrinsics(width, height, focal, focal, width / 2.0, height / 2.0)
    return look_at(np.asarray(camera.eye, float), np.asarray(camera.target, float), camera.up), intrinsics
