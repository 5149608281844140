"""The participant's window process (pygame's dummy video driver; no display), the CLI's --gui, and silence:
nothing the libraries print (pygame's banner, the EGL renderer's "ven = ...") reaches the terminal."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from study.errors import UserError
from study.protocol import Viewer
from study.scenes import load_scene, scene_path
from study.screen.screen import NO_DISPLAY, ParticipantScreen
from study.trial import LiveStatus
from study.worlds.base import WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from tests.study_run.cli_driver import Cli
from tests.study_run.helpers import make_store

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "tests" / "study_run" / "data" / "scripts"
NOISE = ("ven =", "Vendor", "EGL", "pygame", "Hello from", "build time", "GL_", "semaphore", "Destroy")


def _drive(screen: ParticipantScreen, world: PyBulletWorld, ticks: int) -> None:
    world.reset(load_scene(scene_path("pick_and_place")))
    display = screen.attempt_display()
    for k in range(ticks):
        obs = world.step(WorldCommand(velocity=np.array([0.04, 0.0, 0.0])), want_frame=k % 5 == 0)
        display.update(LiveStatus("Treatment I", "grasping", obs.time, 60.0, 0.0, 0.0, None, mode="z"))
        time.sleep(0.03)
    display.close()


def test_the_window_process_draws_the_mirrored_scene_and_ends_cleanly(tmp_path):
    stats = tmp_path / "stats.json"
    screen = ParticipantScreen(Viewer(width=480, height=320), stats_path=str(stats)).open()
    process = screen._process
    try:
        with PyBulletWorld() as world:
            screen.follow(world)
            _drive(screen, world, 20)
    finally:
        screen.close()
    assert process.returncode == 0
    figures = json.loads(stats.read_text())
    assert figures["frames"] >= 2 and figures["render_ms"] > 0  # render_ms > 0: the scene was rendered


def test_no_display_is_one_clear_line(monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(UserError) as info:
        ParticipantScreen(Viewer()).open()
    assert str(info.value) == NO_DISPLAY


def test_nothing_the_libraries_print_reaches_the_terminal():
    script = (
        "from tests.screen.test_screen_window import quiet_session; quiet_session(); print('finished')"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYGAME_HIDE_SUPPORT_PROMPT"}
    env["SDL_VIDEODRIVER"] = "dummy"
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout == "finished\n", done.stdout
    assert done.stderr == "", done.stderr


def quiet_session() -> None:
    """The noisy parts in one process: pygame, the simulation's EGL renderer (wrist frames), the window."""
    screen = ParticipantScreen(Viewer(width=320, height=240)).open()
    try:
        with PyBulletWorld() as world:
            screen.follow(world)
            _drive(screen, world, 12)
    finally:
        screen.close()


def test_run_gui_opens_the_participants_window_and_keeps_the_terminal_clean(tmp_path):
    db = make_store(tmp_path)
    # The conftest's dummy video driver reaches the command (and its window process) through the environment.
    cli = Cli("run", "P01", "--world", "sim", "--input", "scripted", "--script", str(SCRIPTS), "--db", str(db),
              "--gui")  # fmt: skip
    cli.wait_for("Practice 1 of 1, attempt 1")
    cli.send("")
    cli.wait_for("attempt 1 of 2: Enter/s", count=2)
    cli.send("q")
    assert cli.finish(120) == 0, cli.output
    text = cli.output
    assert "Success in" in text and "stopped after" in text
    for noise in NOISE:
        assert noise not in text, (noise, text)


def test_a_monitor_that_is_not_there_is_one_clear_line():
    with pytest.raises(UserError) as info:
        ParticipantScreen(Viewer(display=7)).open()
    message = str(info.value)
    assert "monitor 7" in message and "[viewer] display" in message and "\n" not in message


def test_a_window_that_dies_leaves_the_session_running_and_says_so_once():
    told = []
    screen = ParticipantScreen(Viewer(width=320, height=240), notify=told.append).open()
    screen._process.kill()
    screen._process.wait()
    display = screen.attempt_display()
    for k in range(5):
        display.update(LiveStatus("Treatment I", "grasping", 0.1 * k, 60.0, 0.0, 0.0, None, mode="xy"))
        display.update(LiveStatus("Treatment I", "grasping", 0.1 * k, 60.0, 0.0, 0.0, None, mode="z"))
    display.close()
    screen.close()
    assert screen.lost and len(told) == 1 and "the session goes on without it" in told[0]
