"""A still of the participant's window: the view from the protocol's ``[viewer]`` with the heads-up display,
drawn off screen (EGL or TinyRenderer, pygame's dummy video driver), for ``snapshot --participant-view``."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from study.protocol import Viewer
from study.screen.hud import HudPainter, HudState, import_pygame, view_size
from study.screen.view import VIEW_FAR_M, VIEW_NEAR_M, viewer_camera

if TYPE_CHECKING:
    from study.worlds.pybullet_world import PyBulletWorld


def participant_still(world: PyBulletWorld, viewer: Viewer, state: HudState) -> np.ndarray:
    """(H, W, 3) uint8 RGB: what the participant's window shows now for ``world`` (already reset to its scene)
    and ``state``, at the window's size (``viewer.width`` x ``viewer.height``)."""
    size = view_size(viewer.width, viewer.height)
    pose, intrinsics = viewer_camera(viewer, *size)
    view = world.render_view(pose, intrinsics, near=VIEW_NEAR_M, far=VIEW_FAR_M).rgb
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    pg = import_pygame()
    pg.display.init()
    try:
        surface = pg.Surface((viewer.width, viewer.height))
        HudPainter(pg).draw(surface, state, pg.image.frombuffer(np.ascontiguousarray(view).tobytes(), size, "RGB"))
        return np.ascontiguousarray(pg.surfarray.array3d(surface).transpose(1, 0, 2))
    finally:
        pg.display.quit()
