"""Under a virtual X display (Xvfb; skipped where there is none, as in CI): once an attempt has started, the
scene fills at least a quarter of the participant's real window, read back from the X server's framebuffer."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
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

pytestmark = [pytest.mark.slow, pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb")]


def read_xwd(path: Path) -> np.ndarray:
    """An XWD file (Xvfb's -fbdir framebuffer, or ``xwd -root``) as an (H, W, 3) uint8 RGB image; 24/32-bit."""
    data = path.read_bytes()
    header = np.frombuffer(data[:100], dtype=">u4")
    size, width, height = int(header[0]), int(header[4]), int(header[5])
    byte_order, bpp, stride, ncolors = int(header[7]), int(header[11]), int(header[12]), int(header[19])
    masks = [int(m) for m in header[14:17]]
    assert bpp == 32, f"{bpp} bits per pixel"
    start = size + 12 * ncolors
    rows = np.frombuffer(data[start:start + stride * height], dtype="<u4" if byte_order == 0 else ">u4")
    pixels = rows.reshape(height, stride // 4)[:, :width]
    shifts = [(m & -m).bit_length() - 1 for m in masks]
    return np.stack([(pixels & m) >> s for m, s in zip(masks, shifts, strict=True)], axis=-1).astype(np.uint8)


def window_scene_fraction(window: np.ndarray) -> float:
    """Fraction of a participant's window (H, W, 3) that shows the scene: the view's pixels that are not sky
    (the view's top-left corner is sky from the default viewer)."""
    top, bottom = band_heights(window.shape[0])
    view = window[top : window.shape[0] - bottom].astype(int)
    sky = view[2, 2]
    scene = np.abs(view - sky).sum(axis=-1) > 12
    return float(scene.sum() / (window.shape[0] * window.shape[1]))


def test_the_scene_fills_a_quarter_of_the_participants_window(monkeypatch):
    viewer = Viewer()
    fbdir = Path(tempfile.mkdtemp(prefix="xvfb_"))
    number = next(n for n in range(150, 200) if not Path(f"/tmp/.X{n}-lock").exists())
    size = f"{viewer.width}x{viewer.height}x24"
    command = ["Xvfb", f":{number}", "-screen", "0", size, "-fbdir", str(fbdir), "-nolisten", "tcp"]
    xvfb = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            if (fbdir / "Xvfb_screen0").exists():
                break
            time.sleep(0.05)
        monkeypatch.setenv("DISPLAY", f":{number}")
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
        screen = ParticipantScreen(viewer).open()
        try:
            with PyBulletWorld() as world:
                screen.follow(world)
                world.reset(load_scene(scene_path("pick_and_place")))
                display = screen.attempt_display()
                for _ in range(20):  # the first attempt has started
                    obs = world.step(WorldCommand(velocity=np.array([0.03, 0.0, 0.0])))
                    display.update(LiveStatus("Practice 1 of 1", "object_sensing", obs.time, 60, 0, 0, None))
                    time.sleep(0.05)
                time.sleep(0.5)
                window = read_xwd(fbdir / "Xvfb_screen0")
        finally:
            screen.close()
    finally:
        xvfb.terminate()
        xvfb.wait()
        shutil.rmtree(fbdir, ignore_errors=True)
    fraction = window_scene_fraction(window)
    assert fraction >= 0.25, f"the scene fills {fraction:.0%} of the window"
