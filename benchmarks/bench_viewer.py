"""The participant's view: frames a second on screen and the simulation's pace, two ways side by side.

    .venv/bin/python benchmarks/bench_viewer.py [--seconds 8] [--way both|egl|gui]

Needs Xvfb (``apt-get install xvfb``); the benchmark starts its own virtual display with ``-fbdir``, so the
screen's pixels can be read from a memory-mapped file without any X round trip. While the arm moves back and
forth in real time (the pace a person at the controls gets), a sampler reads the screen 120 times a second
and counts how often the picture changed: the frames a participant sees, whichever way drew them.

- ``egl``: ours. The simulation runs headless (EGL renderer); the participant's window is a separate
  process (``study.screen``) that mirrors the scene, renders it through EGL and shows it with the heads-up
  display in a pygame window, interpolating between control ticks.
- ``gui``: PyBullet's own window (``p.GUI``), its panels and previews off and its camera set to the
  protocol's viewer (distance, yaw, pitch; its field of view cannot be set), the simulation in that client.

Both render the wrist camera at 2 Hz, as under VOSA (the heaviest treatment).

Printed per way: frames a second on screen (changes seen by the sampler), the window's own count where it
has one, and the pace (simulated seconds per wall second; 1.00 is real time) with the worst tick's lateness.
"""

from __future__ import annotations

import argparse
import math
import mmap
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from study.protocol import Viewer
from study.scenes import load_scene, scene_path
from study.trial import LiveStatus
from study.worlds.base import WorldCommand
from tests.support.xvfb import virtual_display

SAMPLE_HZ = 120.0
SCREEN = (1280, 800)


def gui_camera(viewer: Viewer) -> tuple[float, float, float]:
    """(distance m, yaw deg, pitch deg) for ``resetDebugVisualizerCamera`` putting its eye at ``viewer.eye``.

    pybullet's eye sits at target + d (sin yaw cos pitch, -cos yaw cos pitch, -sin pitch).
    """
    offset = np.asarray(viewer.eye) - np.asarray(viewer.target)
    distance = float(np.linalg.norm(offset))
    pitch = -math.degrees(math.asin(offset[2] / distance))
    yaw = math.degrees(math.atan2(offset[0], -offset[1]))
    return distance, yaw, pitch


class ScreenSampler:
    """Counts changes of the virtual display's picture (Xvfb's ``-fbdir`` file), sampled at ``SAMPLE_HZ``."""

    def __init__(self, fb_file: Path) -> None:
        self._file = open(fb_file, "rb")  # noqa: SIM115 - mapped for the sampler's lifetime
        self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        pixels = np.frombuffer(self._map, dtype=np.uint8)
        # Every 7th 4-byte pixel of the last w*h*4 bytes (the XWD header comes first): about 150 000 samples.
        body = pixels[len(pixels) - SCREEN[0] * SCREEN[1] * 4 :]
        self._view = body.view(np.uint32)[::7]
        self.changes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last = self._view.copy()
        period = 1.0 / SAMPLE_HZ
        while not self._stop.is_set():
            now = self._view.copy()
            if not np.array_equal(now, last):
                self.changes += 1
                last = now
            time.sleep(period)

    def __enter__(self) -> ScreenSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


WRIST_EVERY = 5  # wrist frames at 2 Hz with 10 Hz control: VOSA's load, the heaviest treatment


def _moving_attempt(world, seconds: float, on_tick) -> tuple[float, float]:
    """Drive the arm back and forth for ``seconds`` of simulated time, rendering the wrist camera as VOSA
    does (every ``WRIST_EVERY``-th tick); (pace, worst lateness s)."""
    world.reset(load_scene(scene_path("pick_and_place")))
    ticks = round(seconds * world.control_rate_hz)
    start = time.monotonic()
    t_sim0 = world.time
    worst = 0.0
    for k in range(ticks):
        phase = (k // 15) % 2
        v = np.array([0.04 if phase else -0.04, 0.03 if phase else -0.03, 0.0])
        obs = world.step(WorldCommand(velocity=v), want_frame=k % WRIST_EVERY == 0)
        on_tick(obs)
        worst = max(worst, (time.monotonic() - start) - (world.time - t_sim0))
    wall = time.monotonic() - start
    return (world.time - t_sim0) / wall, worst


def bench_egl(viewer: Viewer, seconds: float, fb_file: Path, max_fps: float, render_scale: float) -> dict:
    from study.screen.screen import ParticipantScreen
    from study.worlds.pybullet_world import PyBulletWorld

    stats = Path(tempfile.mkdtemp()) / "stats.json"
    screen = ParticipantScreen(viewer, stats_path=str(stats), max_fps=max_fps, render_scale=render_scale).open()
    world = screen.follow(PyBulletWorld(renderer="egl", realtime=True))
    display = screen.attempt_display()

    def tick(obs) -> None:
        display.update(LiveStatus("Treatment I", "grasping", obs.time, 240.0, 0.0, 0.0, None))

    try:
        _moving_attempt(world, 1.0, tick)  # the window's first frames and the mirror's build
        with ScreenSampler(fb_file) as sampler:
            t0 = time.monotonic()
            pace, worst = _moving_attempt(world, seconds, tick)
            wall = time.monotonic() - t0
    finally:
        screen.close()
        world.close()
    import json

    own = json.loads(stats.read_text())
    return {"fps_screen": sampler.changes / wall, "fps_window": own["frames"] / own["seconds"],
            "render_ms": own["render_ms"], "pace": pace, "worst_late_s": worst}  # fmt: skip


def bench_gui(viewer: Viewer, seconds: float, fb_file: Path) -> dict:
    from study.worlds.pybullet_world import PyBulletWorld
    from study.worlds.sim_render import p

    world = PyBulletWorld(gui=True, realtime=True)
    c = world.client
    for flag in (p.COV_ENABLE_GUI, p.COV_ENABLE_RGB_BUFFER_PREVIEW, p.COV_ENABLE_DEPTH_BUFFER_PREVIEW,
                 p.COV_ENABLE_SEGMENTATION_MARK_PREVIEW):  # fmt: skip
        p.configureDebugVisualizer(flag, 0, physicsClientId=c)
    distance, yaw, pitch = gui_camera(viewer)

    def tick(obs) -> None:
        pass

    try:
        _moving_attempt(world, 1.0, tick)
        p.resetDebugVisualizerCamera(distance, yaw, pitch, list(viewer.target), physicsClientId=c)
        with ScreenSampler(fb_file) as sampler:
            t0 = time.monotonic()
            pace, worst = _moving_attempt(world, seconds, tick)
            wall = time.monotonic() - t0
    finally:
        world.close()
    return {"fps_screen": sampler.changes / wall, "fps_window": float("nan"), "render_ms": float("nan"),
            "pace": pace, "worst_late_s": worst}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="simulated seconds measured per way")
    parser.add_argument("--way", choices=("both", "egl", "gui"), default="both")
    parser.add_argument("--max-fps", type=float, default=30.0, help="the participant's window's frame cap")
    parser.add_argument("--render-scale", type=float, default=0.75, help="rendered pixels per window pixel, a side")
    args = parser.parse_args()
    if shutil.which("Xvfb") is None:
        # make bench runs every benchmark: say why there are no figures, and let the others run.
        print("bench_viewer: skipped, it needs Xvfb (apt-get install xvfb)")
        return
    with virtual_display(SCREEN[0], SCREEN[1]) as (display_name, framebuffer):
        os.environ["DISPLAY"] = display_name
        viewer = Viewer()
        rows = {}
        if args.way in ("both", "egl"):
            for scale in sorted({args.render_scale, 1.0}):
                rows[f"egl + pygame x{scale:g}"] = bench_egl(viewer, args.seconds, framebuffer,
                                                             args.max_fps, scale)  # fmt: skip
        if args.way in ("both", "gui"):
            from study.worlds.sim_render import quiet_stdout

            # PyBullet's window prints its OpenGL vendor lines and more from its own thread: not our figures.
            with quiet_stdout():
                rows["PyBullet GUI"] = bench_gui(viewer, args.seconds, framebuffer)
    print(f"participant's view {viewer.width}x{viewer.height}, {args.seconds:g} s of motion in real time with "
          f"wrist frames at 2 Hz (VOSA), {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(f"{'way':22s} {'fps on screen':>14s} {'fps (window)':>13s} {'render ms':>10s} {'sim pace':>9s} "
          f"{'worst late s':>13s}")  # fmt: skip
    for name, r in rows.items():
        print(f"{name:22s} {r['fps_screen']:14.1f} {r['fps_window']:13.1f} {r['render_ms']:10.1f} "
              f"{r['pace']:8.3f}x {r['worst_late_s']:13.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
