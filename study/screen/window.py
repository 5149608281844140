"""The participant's window, in a process of its own: ``python -m study.screen.window``.

Started by ``study.screen.screen.ParticipantScreen``; it reads pickled messages on standard input:

    ("config", WindowConfig)                  first, once
    ("parts", [VisualPart, ...])              the simulation's visual shapes (after every reset)
    ("poses", sim_time_s, (N, 7) float32, cue) their poses after a control tick; cue: the drop line's (4,)
                                              row (``study.screen.cues.drop_cue``) or None
    ("hud", HudState)                         what the heads-up display shows
    ("close",)                                finish (so does the end of the input)

and answers one line on its standard output once the window is up: ``ready`` or ``error: <why>``; after
``ready``, one line for each key the participant presses or releases in the window (and for the window losing
the keyboard), JSON: ``{"key": "up", "down": true, "shift": false, "time": 1234.5}`` (``time``:
``time.monotonic()`` seconds, the same clock in every process of the machine; key "": the keyboard was lost).
Everything else the libraries print (pygame, the EGL renderer's "ven = ..." lines) goes to /dev/null and the
log named in the config, never to the experimenter's terminal.

Rendering: the mirrored scene (``study.screen.mirror``) through PyBullet's EGL renderer (TinyRenderer where
EGL does not load) at up to ``max_fps`` frames a second: the main view from the protocol's ``[viewer]``, the
second view (``inset``) beside it, and the drop line (``study.screen.cues``) in both. The simulation moves in
control ticks (10 a second by default); the window shows the scene one tick behind, interpolated between the
last two ticks, so the arm moves smoothly at the frame rate instead of jumping ten times a second. A scene
that stands still (between attempts) is not drawn again.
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

if TYPE_CHECKING:  # pybullet, which the HUD-only window (the real arm) never loads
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


@dataclass(frozen=True)
class _Sample:
    """One control tick's scene: sim time (s), the parts' poses ((N, 7)), the drop line's row or None."""

    time: float
    poses: np.ndarray
    cue: np.ndarray | None


@dataclass
class _Inbox:
    """The latest of each message, written by the reader thread and taken by the drawing loop."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    parts: list[VisualPart] | None = None
    parts_version: int = 0
    before: _Sample | None = None
    after: _Sample | None = None
    arrived: float = 0.0
    ticks: int = 0  # poses messages received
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
                sample = _Sample(float(message[1]), message[2], message[3] if len(message) > 3 else None)
                if inbox.after is not None and len(inbox.after.poses) == len(sample.poses):
                    inbox.before = inbox.after
                else:
                    inbox.before = sample
                inbox.after = sample
                inbox.arrived = time.monotonic()
                inbox.ticks += 1
            elif kind == "hud":
                inbox.hud = message[1]
            elif kind == "close":
                inbox.closed = True
                return


def _scene_now(inbox: _Inbox, now: float) -> tuple[np.ndarray, np.ndarray | None, bool] | None:
    """The poses and drop-line row to draw at wall time ``now`` (one tick behind, interpolated), and whether
    they are the latest tick's own (nothing moves until the next one); None before the first tick."""
    from study.screen.mirror import interpolate_poses

    if inbox.after is None or inbox.before is None:
        return None
    before, after = inbox.before, inbox.after
    period = after.time - before.time
    fraction = 1.0 if period <= 0 else min(1.0, (now - inbox.arrived) / period)
    if fraction >= 1.0:
        return after.poses, after.cue, True
    cue = after.cue
    if cue is not None and before.cue is not None:
        cue = (1.0 - fraction) * before.cue + fraction * cue
    return interpolate_poses(before.poses, after.poses, fraction), cue, False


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
    views = None
    if not config.hud_only:
        from study.screen.scene_views import SceneViews

        views = SceneViews(viewer, width, height, config.render_scale)
    inbox = _Inbox()
    threading.Thread(target=_read_messages, args=(messages, inbox), daemon=True).start()
    report.write("ready\n")
    report.flush()
    clock = pg.time.Clock()
    frames, render_s, started = 0, 0.0, time.monotonic()
    drawn: tuple[int, int] | None = None  # the parts' version and the tick last drawn in full
    while True:
        _pass_keys_on(pg, report)
        with inbox.lock:
            if inbox.closed:
                break
            hud = inbox.hud
            parts, version = inbox.parts, inbox.parts_version
            scene = _scene_now(inbox, time.monotonic())
            tick = inbox.ticks
        if views is not None and parts is not None and scene is not None and drawn != (version, tick):
            t = time.perf_counter()
            # The second view, small and looked at less, every other frame while the arm moves (a frame of
            # both costs about 1.25 of the main view's), and always once the scene stands still.
            if views.draw(pg, parts, version, *scene[:2], second_view=scene[2] or frames % 2 == 0):
                render_s += time.perf_counter() - t
                drawn = (version, tick) if scene[2] else None
        # Keys pressed while the view rendered go back now, not a frame later: a key-up's delay is a stop's.
        _pass_keys_on(pg, report)
        if views is None:
            painter.draw(window, hud)
        else:
            painter.draw(window, hud, views.main_surface, views.inset_surface, views.caption)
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
