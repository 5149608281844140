"""Under a virtual X display (Xvfb; skipped where there is none, as in CI): once an attempt has started, the
scene fills at least a quarter of the participant's real window, read back from the X server's framebuffer;
before it, the coming scene shows, still and shaded, under "Waiting for the experimenter"."""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from study.protocol import Viewer
from study.scenes import load_scene, scene_path
from study.screen.hud import band_heights
from study.screen.screen import ParticipantScreen
from study.trial import LiveStatus
from study.worlds.base import WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from tests.screen.frames import read_xwd, window_scene_fraction
from tests.support.xvfb import virtual_display

pytestmark = [pytest.mark.slow, pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb")]


@contextmanager
def _window_on_xvfb(monkeypatch, viewer: Viewer) -> Iterator[tuple[ParticipantScreen, PyBulletWorld, Path]]:
    """The participant's window on a virtual display, following a simulated world; and the display's
    framebuffer file."""
    with virtual_display(viewer.width, viewer.height) as (display_name, framebuffer):
        monkeypatch.setenv("DISPLAY", display_name)
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
        screen = ParticipantScreen(viewer).open()
        try:
            with PyBulletWorld() as world:
                screen.follow(world)
                yield screen, world, framebuffer
        finally:
            screen.close()


def test_the_scene_fills_a_quarter_of_the_participants_window(monkeypatch):
    with _window_on_xvfb(monkeypatch, Viewer()) as (screen, world, framebuffer):
        world.reset(load_scene(scene_path("pick_and_place")))
        display = screen.attempt_display()
        # The first attempt has started; the window is read back until the scene shows (a loaded machine may
        # take a few seconds to draw the first frames) or 20 s have passed.
        deadline = time.monotonic() + 20.0
        fraction = 0.0
        while fraction < 0.25 and time.monotonic() < deadline:
            obs = world.step(WorldCommand(velocity=np.array([0.03, 0.0, 0.0])))
            display.update(LiveStatus("Practice 1 of 1", "object_sensing", obs.time, 60, 0, 0, None))
            time.sleep(0.05)
            if obs.time > 1.0:
                fraction = window_scene_fraction(read_xwd(framebuffer))
    assert fraction >= 0.25, f"the scene fills {fraction:.0%} of the window"


def test_while_waiting_the_window_shows_the_coming_scene_still_under_the_message(monkeypatch):
    viewer = Viewer()
    with _window_on_xvfb(monkeypatch, viewer) as (screen, _world, framebuffer):
        screen.preview(load_scene(scene_path("pick_and_place")), "Practice 1 of 4", "Grasp the red can.")
        deadline = time.monotonic() + 20.0
        fraction = 0.0
        while fraction < 0.25 and time.monotonic() < deadline:
            time.sleep(0.2)
            window = read_xwd(framebuffer)
            fraction = window_scene_fraction(window)
    assert fraction >= 0.25, f"the scene fills {fraction:.0%} of the window while waiting"
    top, bottom = band_heights(viewer.height)
    view = window[top : viewer.height - bottom]
    # Shaded: darker than any unshaded scene (the table alone is lighter), and the message in white over it.
    assert view.mean() < 90, view.mean()
    assert np.all(view >= 235, axis=-1).sum() > 2000  # the message's letters
