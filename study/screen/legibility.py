"""How well the participant's window shows the gripper's offset from an object along each axis.

One picture is two numbers per point: a gripper 1 cm short of a can (x) can look the same as one 1 cm too
high (z), because a combination of the other axes' moves draws the same screen offset. So a view's figure
for an axis is the part of a 1 cm move along it that no move along the other two axes can imitate, in pixels
(``separable_px_per_cm``): zero means that axis cannot be read from that picture at all. Pictures add up: the
main view and a second view, or the main view and the drop line's spot (which moves with x and y, not z;
``study.screen.cues``), are stacked before the residual is taken.

Units: positions in metres (base frame), screen motion in pixels of the image the camera renders.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from study.worlds.sim_render import project_points
from vosa.camera import CameraIntrinsics

AXES = ("x", "y", "z")
STEP_M = 0.005


@dataclass(frozen=True)
class Picture:
    """One thing on the screen that moves with the gripper: the camera it is seen through, and which of the
    gripper's axes move it (the gripper itself: all three; the drop line's spot: x and y, ``(1, 1, 0)``)."""

    pose: np.ndarray
    intrinsics: CameraIntrinsics
    moves_with: tuple[float, float, float] = (1.0, 1.0, 1.0)


def screen_jacobian(picture: Picture, point: np.ndarray, drop_z: float = 0.0) -> np.ndarray:
    """(2, 3) pixels per metre: how ``picture``'s mark moves on the image per metre of gripper motion along
    x, y, z at ``point`` (central differences of 5 mm). A spot (``moves_with`` z = 0) sits at ``drop_z``."""
    centre = np.asarray(point, dtype=float).copy()
    mask = np.asarray(picture.moves_with, dtype=float)
    if mask[2] == 0.0:
        centre[2] = drop_z
    jac = np.zeros((2, 3))
    for axis in range(3):
        if mask[axis] == 0.0:
            continue
        step = np.zeros(3)
        step[axis] = STEP_M
        ahead, behind = project_points(picture.pose, picture.intrinsics, np.stack([centre + step, centre - step]))
        jac[:, axis] = (ahead - behind) / (2.0 * STEP_M)
    return jac


def separable_px_per_cm(pictures: Sequence[Picture], point: np.ndarray, drop_z: float = 0.0) -> np.ndarray:
    """(3,) pixels: per axis, the screen motion of a 1 cm move along it that no move along the other two axes
    can produce, over all ``pictures`` together (the residual of that column of the stacked Jacobian after
    its least-squares fit by the other two columns)."""
    stacked = np.vstack([screen_jacobian(pic, point, drop_z) for pic in pictures]) * 0.01
    out = np.zeros(3)
    for axis in range(3):
        others = np.delete(stacked, axis, axis=1)
        column = stacked[:, axis]
        coef, *_ = np.linalg.lstsq(others, column, rcond=None)
        out[axis] = float(np.linalg.norm(column - others @ coef))
    return out


def px_per_cm(picture: Picture, point: np.ndarray) -> np.ndarray:
    """(3,) pixels: how far the gripper moves on ``picture``'s image per centimetre along x, y, z."""
    return np.asarray(np.linalg.norm(screen_jacobian(picture, point), axis=0) * 0.01, dtype=float)


def axis_angle_deg(picture: Picture, point: np.ndarray, a: int, b: int) -> float:
    """Degrees between the screen directions of axes ``a`` and ``b`` (0-90; 0: one cannot be told from the
    other in this picture)."""
    jac = screen_jacobian(picture, point)
    u, v = jac[:, a], jac[:, b]
    cos = abs(float(u @ v)) / max(float(np.linalg.norm(u) * np.linalg.norm(v)), 1e-12)
    return float(np.degrees(np.arccos(min(1.0, cos))))
