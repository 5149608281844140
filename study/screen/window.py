"""The participant's window, in a process of its own: ``python -m study.screen.window``.

Started by ``study.screen.screen.ParticipantScreen``; it reads pickled messages on standard input:

    ("config", WindowConfig)                  first, once
    ("parts", [VisualPart, ...])              the simulation's visual shapes (after every reset)
    ("poses", sim_time_s, (N, 7) float32)     their poses after a control tick
    ("hud", HudState)                         what the heads-up display shows
    ("close",)                                finish (so does the end of the input)

and answers one line on its standard output once the window is up: ``ready`` or ``error: <why>``; after
``ready``, one line for each key the participant presses or releases in the window (and for the window losing
the keyboard), JSON: ``{"key": "up", "down": true, "shift": false, "time": 1234.5}`` (``time``:
``time.monotonic()`` seconds, the same clock in every process of the machine; key "": the keyboard was lost).
Everything else the libraries print (pygame, the EGL renderer's "ven = ..." lines) goes to /dev/null and the
log named in the config, never to the experimenter's terminal.

Rendering: the mirrored scene (``study.screen.mirror``) through PyBullet's EGL renderer (TinyRenderer where
EGL does not load) at up to ``max_fps`` frames a second. The simulation moves in control ticks (10 a second
by default); the window shows the scene one tick behind, interpolated between the last two ticks, so the
arm moves smoothly at the frame rate instead of jumping ten times a second.
"""

from __future__ import annotations

import json
import os
import pickle
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np

from study.protocol import Viewer
from study.screen.hud import HudPainter, HudState, import_pygame

if TYPE_CHECKING:  # mirror imports pybullet, which the HUD-only window (the real arm) never loads
    from study.screen.mirror import VisualPart


@dataclass(frozen=True)
class WindowConfig:
    """viewer: the camera and window (``study.protocol.Viewer``). hud_only: no 3-D view (the real arm).
    max_fps: frame-rate cap. render_scale: the view is rendered at this fraction of the window's pixels per
    side and scaled up (software rendering costs about the pixel count: 0.75 renders 56 % of them).
    stats_path: where to write {"frames", "seconds", "render_ms"} at the end (JSON; "" none). title: the
    window's title."""

    viewer: Viewer
    hud_only: bool = False
    max_fps: float = 30.0
    render_scale: float = 0.75
    stats_path: str = ""
    title: str = "Robot arm study"  # never a treatment's name: the participant reads the title bar too


@dataclass
class _Inbox:
    """The latest of each message, written by the reader thread and taken by the drawing loop."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    parts: list[VisualPart] | None = None
    parts_version: int = 0
    before: tuple[float, np.ndarray] | None = None
    after: tuple[float, np.ndarray] | None = None
    arrived: float = 0.0
    hud: HudState = field(default_factory=HudState)
    closed: bool = False


def _read_messages(stream: BinaryIO, inbox: _Inbox) -> None:
    while True:
        try:
            message = pickle.load(stream)
        except (EOFError, pickle.UnpicklingError, OSError):
            message = ("close",)
        kind = message[0]
        with inbox.lock:
            if kind == "parts":
                inbox.parts = message[1]
                inbox.parts_version += 1
                inbox.before = inbox.after = None
            elif kind == "poses":
                sample = (float(message[1]), message[2])
                if inbox.after is not None and len(inbox.after[1]) == len(sample[1]):
                    inbox.before = inbox.after
                else:
                    inbox.before = sample
                inbox.after = sample
                inbox.arrived = time.monotonic()
            elif kind == "hud":
                inbox.hud = message[1]
            elif kind == "close":
                inbox.closed = True
                return


def _scene_poses(inbox: _Inbox, now: float) -> np.ndarray | None:
    """The poses to draw at wall time ``now``: one tick behind, interpolated."""
    from study.screen.mirror import interpolate_poses

    if inbox.after is None or inbox.before is None:
        return None
    (t0, a), (t1, b) = inbox.before, inbox.after
    period = t1 - t0
    if period <= 0:
        return b
    return interpolate_poses(a, b, (now - inbox.arrived) / period)


def _pass_keys_on(pg: Any, report: Any) -> None:
    """Write the window's key events to ``report`` (one JSON line each, see the module's docstring)."""
    lines = []
    for event in pg.event.get():
        if event.type in (pg.KEYDOWN, pg.KEYUP):
            lines.append({"key": pg.key.name(event.key), "down": event.type == pg.KEYDOWN,
                          "shift": bool(event.mod & pg.KMOD_SHIFT), "time": time.monotonic()})  # fmt: skip
        elif event.type == pg.WINDOWFOCUSLOST:
            # No key-up comes for a key held while the participant clicked elsewhere.
            lines.append({"key": "", "down": False, "shift": False, "time": time.monotonic()})
        # pg.QUIT is ignored: the participant cannot close the window; the session does.
    if lines:
        try:
            report.write("".join(json.dumps(line) + "\n" for line in lines))
            report.flush()
        except (BrokenPipeError, OSError, ValueError):
            pass  # the session has gone; the end of the messages closes this window


def run_window(config: WindowConfig, messages: BinaryIO, report: Any) -> None:
    """Open the window, report ready, draw until told to close."""
    # SDL's accelerated window surface makes a GLX context current, which takes the EGL renderer's context
    # away (X_GLXMakeCurrent fails and the process dies); the view is blitted from memory anyway.
    os.environ["SDL_FRAMEBUFFER_ACCELERATION"] = "0"
    pg = import_pygame()
    pg.display.init()
    viewer = config.viewer
    # Full screen: the monitor's own resolution (size 0, 0), so nothing is rescaled by the monitor.
    window_size, flags = ((0, 0), pg.FULLSCREEN) if viewer.fullscreen else ((viewer.width, viewer.height), 0)
    try:
        window = pg.display.set_mode(window_size, flags, display=viewer.display)
    except pg.error as exc:
        report.write(f"error: --gui: the participant's window did not open on monitor {viewer.display} ({exc}); "
                     "check the protocol's [viewer] display and fullscreen\n")
        report.flush()
        return
    pg.display.set_caption(config.title)
    painter = HudPainter(pg)
    width, height = window.get_size()
    _, middle, _ = painter.bands(width, height)
    mirror = client = renderer = None
    if not config.hud_only:
        from study.screen.mirror import MirrorScene
        from study.screen.view import VIEW_FAR_M, VIEW_NEAR_M, viewer_camera
        from study.worlds.sim_render import connect, load_egl_plugin, p, render

        client = connect(p.DIRECT)
        renderer = p.ER_BULLET_HARDWARE_OPENGL if load_egl_plugin(client) >= 0 else p.ER_TINY_RENDERER
        mirror = MirrorScene(client)
        scale = min(1.0, max(0.1, config.render_scale))
        size = (max(16, round(middle.width * scale)), max(16, round(middle.height * scale)))
        pose, intrinsics = viewer_camera(viewer, *size)
    inbox = _Inbox()
    threading.Thread(target=_read_messages, args=(messages, inbox), daemon=True).start()
    report.write("ready\n")
    report.flush()
    clock = pg.time.Clock()
    frames, render_s, started = 0, 0.0, time.monotonic()
    built_version = 0
    view_surface = None
    while True:
        _pass_keys_on(pg, report)
        with inbox.lock:
            if inbox.closed:
                break
            hud = inbox.hud
            parts, version = inbox.parts, inbox.parts_version
            poses = _scene_poses(inbox, time.monotonic())
        if mirror is not None and client is not None and renderer is not None and parts is not None \
                and poses is not None:
            if version != built_version:
                mirror.build(parts)
                built_version = version
            if len(poses) == len(mirror.parts):
                t = time.perf_counter()
                mirror.set_poses(poses)
                image = render(client, pose, intrinsics, renderer, near=VIEW_NEAR_M, far=VIEW_FAR_M,
                               segmentation=False)  # fmt: skip
                view_surface = pg.image.frombuffer(image.rgb.tobytes(), size, "RGB")
                if size != middle.size:
                    view_surface = pg.transform.smoothscale(view_surface, middle.size)
                render_s += time.perf_counter() - t
        # Keys pressed while the view rendered go back now, not a frame later: a key-up's delay is a stop's.
        _pass_keys_on(pg, report)
        painter.draw(window, hud, view_surface if not config.hud_only else None)
        pg.display.flip()
        frames += 1
        clock.tick(config.max_fps)
    if config.stats_path:
        seconds = time.monotonic() - started
        with open(config.stats_path, "w") as f:
            json.dump({"frames": frames, "seconds": seconds, "render_ms": 1000 * render_s / max(frames, 1)}, f)
    pg.display.quit()


def main() -> None:
    # Only the ready line goes to our standard output; whatever the libraries print goes to /dev/null.
    report = os.fdopen(os.dup(1), "w")
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    messages = sys.stdin.buffer
    kind, config = pickle.load(messages)
    if kind != "config":
        report.write("error: the participant's window got no configuration\n")
        return
    run_window(config, messages, report)


if __name__ == "__main__":
    main()
