"""The participant's 3-D views, drawn from a mirror of the simulation: the main view (the protocol's
``[viewer]`` eye and target), the second view at right angles beside it (``[viewer] inset``), and the drop
line (``study.screen.cues``) in both. Used by the window's process (``study.screen.window``) and by the still
of ``snapshot --participant-view`` (``study.screen.still``), so both show the same picture.

Sizes are pixels of the window; poses are metres and quaternions (x, y, z, w) in the base frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from study.protocol import Viewer
from study.screen.cues import draw_drop_line, drop_line_pixels
from study.screen.hud import inset_size, view_size
from study.screen.mirror import MirrorScene, VisualPart
from study.screen.view import INSET_NAMES, INSETS, VIEW_FAR_M, VIEW_NEAR_M, inset_camera, viewer_camera
from study.worlds.sim_render import connect, disconnect, load_egl_plugin, p, render
from vosa.camera import CameraIntrinsics

Camera = tuple[np.ndarray, CameraIntrinsics]  # base_T_camera (OpenCV axes), intrinsics


class SceneViews:
    """The participant's 3-D views of a mirrored scene: the main view and the second view (``viewer.inset``) of
    a ``width`` x ``height`` window, with the drop line (``viewer.depth_cues``), as pygame surfaces.

    render_scale: rendered pixels per shown pixel, per side (scaled up to the shown size). egl: use PyBullet's
    EGL renderer when it loads (TinyRenderer otherwise; a process may hold only one EGL renderer, so a
    process that simulates with one draws its views with TinyRenderer).
    """

    def __init__(self, viewer: Viewer, width: int, height: int, render_scale: float = 1.0, egl: bool = True) -> None:
        self.client = connect(p.DIRECT)
        egl_loaded = egl and load_egl_plugin(self.client) >= 0
        self.renderer = p.ER_BULLET_HARDWARE_OPENGL if egl_loaded else p.ER_TINY_RENDERER
        self.mirror = MirrorScene(self.client)
        self.depth_cues = viewer.depth_cues
        scale = min(1.0, max(0.1, render_scale))
        has_inset = viewer.inset != "none"
        # Per view (the main one, then the second): the camera at the rendered size and at the shown size, and
        # its clipping planes.
        self.cameras: list[tuple[Camera, Camera, tuple[float, float]]] = []
        sizes = [view_size(width, height, has_inset), *([inset_size(width, height)] if has_inset else [])]
        for k, shown in enumerate(sizes):
            size = (max(16, round(shown[0] * scale)), max(16, round(shown[1] * scale)))
            if k == 0:
                self.cameras.append((viewer_camera(viewer, *size), viewer_camera(viewer, *shown),
                                     (VIEW_NEAR_M, VIEW_FAR_M)))  # fmt: skip
            else:
                clip = (INSETS[viewer.inset].near_m, INSETS[viewer.inset].far_m)
                self.cameras.append((inset_camera(viewer.inset, *size), inset_camera(viewer.inset, *shown), clip))
        self.caption = f"Seen {INSET_NAMES[viewer.inset]}" if has_inset else ""
        self.main_surface: Any = None
        self.inset_surface: Any = None
        self._built = 0

    def draw(
        self,
        pg: Any,
        parts: list[VisualPart],
        version: int,
        poses: np.ndarray,
        cue: np.ndarray | None,
        second_view: bool = True,
    ) -> bool:
        """Render the views for ``poses`` ((N, 7), the order of ``parts``) and the drop line's ``cue`` row (or
        None); ``version`` changes when ``parts`` do. second_view: render the second view too (False keeps its
        last picture). False when the poses do not fit the parts (a message of a new layout is on its way)."""
        if version != self._built:
            self.mirror.build(parts)
            self._built = version
        if len(poses) != len(self.mirror.parts):
            return False
        self.mirror.set_poses(poses)
        for k, ((pose, intrinsics), (shown_pose, shown), (near, far)) in enumerate(self.cameras):
            if k > 0 and not second_view and self.inset_surface is not None:
                continue
            image = render(self.client, pose, intrinsics, self.renderer, near=near, far=far, segmentation=False)
            size, shown_size = (intrinsics.width, intrinsics.height), (shown.width, shown.height)
            surface = pg.image.frombytes(image.rgb.tobytes(), size, "RGB")  # a copy: the line is drawn on it
            if size != shown_size:
                surface = pg.transform.smoothscale(surface, shown_size)
            if self.depth_cues and cue is not None:
                draw_drop_line(pg, surface, drop_line_pixels(shown_pose, shown, cue))
            if k == 0:
                self.main_surface = surface
            else:
                self.inset_surface = surface
        return True

    def close(self) -> None:
        """Disconnect the mirror client."""
        disconnect(self.client)
