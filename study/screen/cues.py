"""Depth cues of the participant's view: a drop line from the gripper straight down to the first surface under
it, and a dark spot where it lands.

A person looking at the table from behind the arm sees forward (+x) and up (+z) both as "up the screen", so a
gripper 2 cm short of a can looks the same as one 2 cm too high. The spot is where the gripper is over the
table or the object (forward and sideways), and the line's dashes, a dash and a gap every ``DASH_PITCH_M``
(2 cm), count its height above that surface. The simulating side finds where the line lands (``drop_cue``, a ray test in
its own client, where the bodies collide); the window projects it into each view (``drop_line_pixels``) and
draws it over the rendered picture (``draw_drop_line``), so the gripper cannot hide it.

Units: metres, base frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from study.worlds.sim_render import p, project_points
from vosa.camera import CameraIntrinsics

DASH_PITCH_M = 0.02  # a dash and a gap every 2 cm: the dashes count the height
DASH_LENGTH_M = 0.011
MAX_DASHES = 30  # lines longer than 60 cm are drawn to 60 cm
SPOT_RADIUS_M = 0.015
SPOT_SIDES = 16
LINE_RGB = (240, 60, 190)  # magenta: no object, fixture or part of the arm has it
OUTLINE_RGB = (20, 20, 24)
SPOT_RGB = (35, 35, 40)
RAY_LENGTH_M = 2.0
MAX_RAY_HITS = 8


def drop_cue(client: int, top: np.ndarray, ignore: int) -> np.ndarray:
    """(4,) float32: ``top`` (the TCP, m) and the z of the nearest surface straight below it, not counting
    body ``ignore`` (the robot) nor a body the line starts in or on (the object the gripper is at, not over);
    the top's own z when nothing is below it (the line is not drawn)."""
    start = np.asarray(top, dtype=float)
    end = start - np.array([0.0, 0.0, RAY_LENGTH_M])
    landing, nearest = float(start[2]), 1.0
    # Every surface the ray crosses (pybullet reports them one at a time, in no particular order).
    for k in range(MAX_RAY_HITS):
        uid, _link, fraction, position, _normal = p.rayTestBatch(
            [start.tolist()], [end.tolist()], reportHitNumber=k, physicsClientId=client
        )[0]
        if uid < 0:
            break
        if uid != ignore and 1e-6 < fraction < nearest:
            landing, nearest = float(position[2]), float(fraction)
    return np.array([start[0], start[1], start[2], landing], dtype=np.float32)


def drop_line_pixels(base_T_camera: np.ndarray, intrinsics: CameraIntrinsics, cue: np.ndarray) -> DropLinePixels:
    """Where the drop line of ``cue`` ((4,): top x, y, z, landing z; m) falls in a picture of the camera
    ``base_T_camera`` / ``intrinsics``: its dashes (a dash and a gap every 2 cm, from the surface up) and the
    spot's outline, in pixels; empty when the row is NaN, nothing is below the top, or it is behind the camera.
    A line shorter than a dash (the gripper just above a surface) is its spot alone."""
    x, y, top, landing = (float(v) for v in cue)
    if not np.isfinite([x, y, top, landing]).all() or top <= landing:
        return DropLinePixels((), ())
    n = min(MAX_DASHES, int((top - landing) / DASH_PITCH_M + 1e-9)) if top - landing >= DASH_LENGTH_M else 0
    starts = landing + DASH_PITCH_M * np.arange(n) + (DASH_PITCH_M - DASH_LENGTH_M) / 2.0
    ends = np.stack([starts, starts + DASH_LENGTH_M], axis=1).reshape(-1)
    points = np.column_stack([np.full(len(ends), x), np.full(len(ends), y), ends])
    angles = np.linspace(0.0, 2.0 * np.pi, SPOT_SIDES, endpoint=False)
    rim = np.column_stack([x + SPOT_RADIUS_M * np.cos(angles), y + SPOT_RADIUS_M * np.sin(angles),
                           np.full(SPOT_SIDES, landing)])  # fmt: skip
    px = project_points(base_T_camera, intrinsics, np.vstack([points, rim]))
    if np.isnan(px).any():
        return DropLinePixels((), ())
    dash_px = px[: len(points)].reshape(-1, 2, 2)
    dashes = tuple(((float(a[0]), float(a[1])), (float(b[0]), float(b[1]))) for a, b in dash_px)
    spot = tuple((float(u), float(v)) for u, v in px[len(points) :])
    return DropLinePixels(dashes, spot)


@dataclass(frozen=True)
class DropLinePixels:
    """The drop line in one picture: dashes ((start, end) pixel pairs, from the surface up) and the spot's
    outline (pixel points); both empty: nothing to draw."""

    dashes: tuple[tuple[tuple[float, float], tuple[float, float]], ...]
    spot: tuple[tuple[float, float], ...]


def draw_drop_line(pg: Any, surface: Any, line: DropLinePixels) -> None:
    """Draw ``line`` over a rendered picture (pygame ``surface``), over whatever is in front of it: from behind
    the arm the gripper itself would hide the line under it."""
    if len(line.spot) >= 3:
        pg.draw.polygon(surface, SPOT_RGB, line.spot)
        pg.draw.polygon(surface, LINE_RGB, line.spot, width=2)
    for start, end in line.dashes:
        pg.draw.line(surface, OUTLINE_RGB, start, end, width=5)
        pg.draw.line(surface, LINE_RGB, start, end, width=3)
