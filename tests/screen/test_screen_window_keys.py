"""Under a virtual X display (Xvfb) with xdotool (skipped where either is missing): Up held for 2 s in the
participant's window moves the simulated arm (the experimenter's status line counts the input) and the arm
stops within 0.3 s of the key-up. The whole path is real: X key events, SDL in the window's process, the pipe
back, ``KeyboardDevice(window=screen)``, the trial loop and the simulation at real-time pace."""

from __future__ import annotations

import io
import shutil
import subprocess
import threading
import time

import numpy as np
import pytest
from rich.console import Console

from study.inputs.keyboard import KeyboardDevice
from study.protocol import Viewer
from study.scenes import load_scene, scene_path
from study.screen.screen import ParticipantScreen
from study.trial import DisplayGroup, LiveStatus, RichStatusDisplay, run_attempt
from study.worlds.pybullet_world import PyBulletWorld
from tests.support.xvfb import virtual_display
from vosa.assistance import make_policy

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("Xvfb") is None or shutil.which("xdotool") is None, reason="needs Xvfb, xdotool"),
]
HOLD_S = 2.0
STOP_WITHIN_S = 0.3
SPEED_M_S = 0.05


class _Recorder:
    """A status display that keeps (wall time, input magnitude) of every tick."""

    def __init__(self) -> None:
        self.ticks: list[tuple[float, float]] = []

    def update(self, status: LiveStatus) -> None:
        self.ticks.append((time.monotonic(), status.input_magnitude))

    def message(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def _window_id(display: str, pid: int, timeout_s: float = 20.0) -> str:
    """The X window of process ``pid`` (SDL sets _NET_WM_PID; xdotool's --name misses SDL's UTF-8 title)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = subprocess.run(["xdotool", "search", "--pid", str(pid)], env={"DISPLAY": display},
                               capture_output=True, text=True)  # fmt: skip
        if found.stdout.split():
            return found.stdout.split()[0]
        time.sleep(0.2)
    raise AssertionError(f"no window of process {pid} on {display}")


def _xdotool(display: str, *args: str) -> None:
    subprocess.run(["xdotool", *args], env={"DISPLAY": display}, check=True, timeout=10)


def test_up_held_in_the_window_moves_the_arm_and_it_stops_within_0_3_s_of_the_key_up(monkeypatch):
    viewer = Viewer(width=480, height=320)
    samples: list[tuple[float, np.ndarray, float]] = []  # wall time, TCP position (m), |u_h|
    times: dict[str, float] = {}
    with virtual_display(viewer.width, viewer.height) as (display_name, _framebuffer):
        monkeypatch.setenv("DISPLAY", display_name)
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
        screen = ParticipantScreen(viewer, render_scale=0.5).open()
        assert screen._process is not None
        window_id = _window_id(display_name, screen._process.pid)

        def hold_up() -> None:
            while not samples:
                time.sleep(0.02)
            time.sleep(0.5)  # the attempt has run a few ticks with nothing pressed
            _xdotool(display_name, "windowfocus", "--sync", window_id)
            times["down"] = time.monotonic()
            _xdotool(display_name, "keydown", "--window", window_id, "Up")
            time.sleep(HOLD_S)
            _xdotool(display_name, "keyup", "--window", window_id, "Up")
            times["up"] = time.monotonic()

        def stop() -> tuple[str, str] | None:
            return ("aborted", "test over") if "up" in times and time.monotonic() > times["up"] + 1.0 else None

        line = io.StringIO()
        recorder = _Recorder()
        try:
            with PyBulletWorld(realtime=True, speed_limit_m_s=SPEED_M_S) as world:
                screen.follow(world)
                presser = threading.Thread(target=hold_up, daemon=True)
                presser.start()
                display = DisplayGroup(RichStatusDisplay(Console(file=line, force_terminal=True, width=200)),
                                       screen.attempt_display(), recorder)  # fmt: skip
                with KeyboardDevice(window=screen, speed_m_s=SPEED_M_S) as device:
                    run_attempt(
                        world, device, make_policy("teleop"), load_scene(scene_path("pick_and_place")),
                        control_rate_hz=10, perception_rate_hz=2, time_limit_s=30, display=display,
                        on_sample=lambda row: samples.append(
                            (time.monotonic(), np.array(row["ee_position"]), float(np.linalg.norm(row["u_h"])))),
                        on_intents=lambda t, s: None, should_stop=stop, label="Practice 1 of 1",
                    )  # fmt: skip
                display.close()
                presser.join(5)
        finally:
            screen.close()
    moving = [k for k, sample in enumerate(samples) if sample[2] > 0.5]
    assert moving, "the key held in the window never reached the arm"
    first, last = moving[0], moving[-1]
    # The command read at the last moving tick drives the arm until the next read: then it has stopped.
    stopped_after_s = samples[last + 1][0] - times["up"]
    held_wall_s = samples[last + 1][0] - samples[first][0]
    held_sim_s = len(moving) * 0.1
    travel = samples[-1][1] - samples[0][1]
    print(f"held {held_wall_s:.2f} s ({held_sim_s:.1f} s simulated) of {HOLD_S} s; stopped {stopped_after_s:+.3f} s "
          f"after the key-up; travel {travel.round(4).tolist()} m")
    assert stopped_after_s <= STOP_WITHIN_S, (stopped_after_s, times)
    # Held, not repeated: from the tick the key-down reached the arm to the key-up every tick moved it (a dropped
    # key or a key-repeat gap would leave a tick without input between them).
    assert moving == list(range(first, last + 1)), moving
    # Moving for the whole hold, less the key-down's way to the arm, which a loaded machine lengthens (at load 10 a
    # hold measured 1.5 s of 2 from the first moving tick): that delay is the machine's, not the hold's.
    started_after_s = samples[first][0] - times["down"]
    assert held_wall_s >= HOLD_S - 0.3 - max(0.0, started_after_s), (held_wall_s, started_after_s)
    # Up is +x in the x-y mode: forward at 5 cm/s for every tick it was held, nothing sideways. (A loaded
    # machine may simulate fewer ticks than the wall clock's: the pace falls below real time.)
    assert held_sim_s >= 0.5 and travel[0] == pytest.approx(SPEED_M_S * held_sim_s, abs=0.01), (held_sim_s, travel)
    assert abs(travel[1]) < 0.01, travel
    # The experimenter's line counted the input: 10 x the seconds at full deflection.
    assert recorder.ticks[-1][1] == pytest.approx(10 * held_sim_s, abs=1.0)
    assert f"input {recorder.ticks[-1][1]:6.1f}" in line.getvalue()
