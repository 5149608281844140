"""A still of the participant's window: the views of the protocol's ``[viewer]`` (the main view, the second
view and the drop line) with the heads-up display, drawn off screen (pygame's dummy video driver), for
``snapshot --participant-view`` and the tests: the same ``SceneViews`` the window draws with."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from study.protocol import Viewer
from study.screen.hud import HudPainter, HudState, import_pygame

if TYPE_CHECKING:
    from study.worlds.pybullet_world import PyBulletWorld


def participant_still(world: PyBulletWorld, viewer: Viewer, state: HudState) -> np.ndarray:
    """(H, W, 3) uint8 RGB: what the participant's window shows now for ``world`` (already reset to its scene)
    and ``state``, at the window's size (``viewer.width`` x ``viewer.height``)."""
    from study.screen.cues import drop_cue
    from study.screen.mirror import part_poses, visual_parts
    from study.screen.scene_views import SceneViews

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    pg = import_pygame()
    pg.display.init()
    # TinyRenderer: the world may hold this process's one EGL renderer.
    views = SceneViews(viewer, viewer.width, viewer.height, egl=False)
    try:
        parts = visual_parts(world.client)
        cue = drop_cue(world.client, world.arm.tcp_pose()[0], world.robot) if viewer.depth_cues else None
        views.draw(pg, parts, 1, part_poses(world.client, parts), cue)
        surface = pg.Surface((viewer.width, viewer.height))
        HudPainter(pg).draw(surface, state, views.main_surface, views.inset_surface, views.caption)
        return np.ascontiguousarray(pg.surfarray.array3d(surface).transpose(1, 0, 2))
    finally:
        views.close()
        pg.display.quit()
