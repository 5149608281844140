"""The session's handle on the participant's window, and the live display the trial loop feeds it.

    screen = ParticipantScreen(protocol.viewer, keys=KEY_LEGEND)   # hud_only=True on the real arm
    screen.open()                                       # the window process starts; "waiting for the experimenter"
    world = screen.follow(PyBulletWorld(...))           # the view mirrors this world's client
    screen.preview(scene, label, instructions)          # the next attempt's scene, still, under "waiting"
    display = screen.attempt_display()                  # a study.trial.StatusDisplay for one attempt
    ...                                                 # run_attempt(..., display=display); display.close()
    screen.close()

``SceneWhileWaiting(experimenter, screen, scene_of)`` previews each attempt's scene while the experimenter is
asked to start it (``run --gui``).

The window runs in its own process (``study.screen.window``), so drawing never holds up the control loop;
each tick costs this process one read of the bodies' poses (about 0.1 ms) and a write to a pipe. If the
window dies, the session goes on without it and the experimenter is told once.

The keys the participant presses in the window come back over the window's standard output: the screen is
the ``study.inputs.keyboard.KeySource`` of ``KeyboardDevice(window=screen)`` (``key_events``).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import pickle
import select
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from typing import IO, TYPE_CHECKING

from study.errors import UserError
from study.inputs.keyboard import KeyEvent
from study.protocol import Viewer
from study.screen.hud import MODE_XY, MODE_Z, HudState
from study.screen.window import WindowConfig
from study.trial import LiveStatus

if TYPE_CHECKING:  # mirror and pybullet_world import pybullet, which the HUD-only screen (the real arm) never loads
    from study.scenes import Scene
    from study.screen.mirror import VisualPart
    from study.session import Decision, Experimenter, Step
    from study.trial import AttemptResult
    from study.worlds.pybullet_world import PyBulletWorld

READY_TIMEOUT_S = 30.0
NO_DISPLAY = "--gui: no display here (DISPLAY is not set); run without --gui, or on the lab machine's desktop"


def has_display() -> bool:
    """Whether a window can open: an X or Wayland display, or SDL's headless drivers (tests)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                or os.environ.get("SDL_VIDEODRIVER") in ("dummy", "offscreen"))  # fmt: skip


class ParticipantScreen:
    """The participant's window (3-D view of the simulation and the heads-up display, or the display alone).

    viewer: the protocol's ``[viewer]``. keys: the key legend shown at the bottom ("" for a controller).
    hud_only: no 3-D view (the real arm). notify: how the experimenter is told that the window was lost.
    stats_path: the window writes its frame count there at the end (benchmarks). max_fps: frame-rate cap.
    render_scale: the view's rendered pixels per window pixel, per side (``WindowConfig``).
    """

    def __init__(
        self,
        viewer: Viewer,
        *,
        keys: str = "",
        hud_only: bool = False,
        notify: Callable[[str], None] | None = None,
        stats_path: str = "",
        max_fps: float = 30.0,
        render_scale: float = 0.75,
    ) -> None:
        self.config = WindowConfig(
            viewer=viewer, hud_only=hud_only, max_fps=max_fps, stats_path=stats_path, render_scale=render_scale
        )
        self.keys = keys
        self._notify = notify
        self._process: subprocess.Popen[bytes] | None = None
        self._lock = threading.Lock()
        self._world: PyBulletWorld | None = None
        self._layout: tuple[int, ...] = ()
        self._parts: list[VisualPart] = []
        self._last_hud: HudState | None = None
        self._log_path = ""
        self._keys: collections.deque[KeyEvent] = collections.deque()
        self._key_reader: threading.Thread | None = None
        self.lost = False

    # ------------------------------------------------------------------ the process

    def open(self) -> ParticipantScreen:
        """Start the window process and wait until its window is up; ``UserError`` when it cannot open."""
        if not has_display():
            raise UserError(NO_DISPLAY)
        fd, self._log_path = tempfile.mkstemp(prefix="vosa_screen_", suffix=".log")
        env = dict(os.environ, PYGAME_HIDE_SUPPORT_PROMPT="1")
        self._process = subprocess.Popen([sys.executable, "-m", "study.screen.window"], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=fd, env=env)  # fmt: skip
        os.close(fd)
        self._send(("config", self.config))
        line = self._ready_line()
        if line != "ready":
            self.close()
            raise UserError(line.removeprefix("error: ") or f"the participant's window did not start (log: "
                            f"{self._log_path})")  # fmt: skip
        assert self._process.stdout is not None
        self._key_reader = threading.Thread(target=self._read_keys, args=(self._process.stdout,), daemon=True)
        self._key_reader.start()
        self.show(HudState(waiting=True, keys=self.keys))
        return self

    def _read_keys(self, stream: IO[bytes]) -> None:
        """The window's key lines, into the queue ``key_events`` empties (ends with the window's output)."""
        with stream:
            for raw in stream:
                try:
                    line = json.loads(raw)
                    event = KeyEvent(str(line["key"]), bool(line["down"]), bool(line["shift"]), float(line["time"]))
                except (ValueError, KeyError, TypeError):
                    continue  # not a key line (nothing else is written after "ready")
                self._keys.append(event)

    @property
    def reads_keys(self) -> bool:
        """Whether the window is up and passing its keys back (a lost window passes none)."""
        return self._process is not None and not self.lost and self._process.poll() is None

    def key_events(self) -> list[KeyEvent]:
        """The key events of the window since the last call, oldest first (``study.inputs.keyboard.KeySource``)."""
        events = []
        while self._keys:
            events.append(self._keys.popleft())
        return events

    def _ready_line(self) -> str:
        assert self._process is not None and self._process.stdout is not None
        out = self._process.stdout
        ready, _, _ = select.select([out], [], [], READY_TIMEOUT_S)
        if not ready:
            return ""
        return out.readline().decode(errors="replace").strip()

    def _send(self, message: tuple[object, ...]) -> None:
        if self.lost or self._process is None or self._process.stdin is None:
            return
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        with self._lock:
            try:
                self._process.stdin.write(data)
                self._process.stdin.flush()
            except (BrokenPipeError, OSError, ValueError):
                self.lost = True
                if self._notify is not None:
                    self._notify(f"the participant's window closed; the session goes on without it "
                                 f"(log: {self._log_path})")  # fmt: skip

    def close(self) -> None:
        """Close the window and end its process (killed if it does not end within 5 s). Idempotent."""
        process, self._process = self._process, None
        if process is None:
            return
        try:
            if process.stdin is not None and not self.lost:
                process.stdin.write(pickle.dumps(("close",)))
                process.stdin.close()
        except (BrokenPipeError, OSError, ValueError):
            pass
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        if self._key_reader is not None:
            self._key_reader.join(timeout=5.0)  # it ends (and closes the pipe) at the window's end of output
            self._key_reader = None
        elif process.stdout is not None:
            process.stdout.close()
        if process.returncode == 0 and self._log_path:
            os.unlink(self._log_path)

    def __enter__(self) -> ParticipantScreen:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ what it shows

    def follow(self, world: PyBulletWorld) -> PyBulletWorld:
        """Mirror ``world`` (its bodies, through its pybullet ``client``) in the view; returns the world, so a
        world factory can wrap its result."""
        self._world = world
        self._layout = ()
        return world

    def show(self, state: HudState) -> None:
        """Show ``state`` on the heads-up display (sent only when it changed)."""
        if state != self._last_hud:
            self._last_hud = state
            self._send(("hud", state))

    def send_scene(self, sim_time_s: float) -> None:
        """Send the followed world's bodies (again after a reset or a new body) and their poses now."""
        if self._world is None or self.config.hud_only or self.lost:
            return
        from study.screen.cues import drop_cue
        from study.screen.mirror import layout_key, part_poses, visual_parts

        world = self._world
        client = world.client
        layout = layout_key(client)
        if layout != self._layout:
            self._layout = layout
            self._parts = visual_parts(client)
            self._send(("parts", self._parts))
        cue = drop_cue(client, world.arm.tcp_pose()[0], world.robot) if self.config.viewer.depth_cues else None
        self._send(("poses", float(sim_time_s), part_poses(client, self._parts), cue))

    def preview(self, scene: Scene, label: str = "", instructions: str = "") -> None:
        """Show ``scene`` as the next attempt will start in it, still, under "Waiting for the experimenter"
        (the followed world is reset to it; the attempt resets it again). The HUD alone without a world."""
        if self._world is not None and not self.config.hud_only and not self.lost:
            self._world.reset(scene)
            self.send_scene(0.0)
        self.show(HudState(label=label, waiting=True, keys=self.keys, instructions=instructions))

    def attempt_display(self) -> ParticipantDisplay:
        """A live display for one attempt (``study.trial.StatusDisplay``); its ``close`` shows "waiting"."""
        return ParticipantDisplay(self)


class ParticipantDisplay:
    """One attempt on the participant's screen: the trial loop's ``update`` each tick, ``message``, ``close``."""

    def __init__(self, screen: ParticipantScreen) -> None:
        self.screen = screen
        self._state = HudState(waiting=True, keys=screen.keys)

    def update(self, status: LiveStatus) -> None:
        # Whole seconds on the display: one HUD message a second, not one a tick.
        self._state = HudState(
            label=status.label, mode=MODE_Z if status.mode == "z" else MODE_XY,
            gripper_closed=status.gripper_closed, elapsed_s=float(int(status.elapsed_s)),
            time_limit_s=status.time_limit_s, instructions=status.instructions, keys=self.screen.keys,
            waiting=False, message=self._state.message,
        )  # fmt: skip
        self.screen.show(self._state)
        self.screen.send_scene(status.elapsed_s)

    def message(self, text: str) -> None:
        self._state = dataclasses.replace(self._state, message=text)
        self.screen.show(self._state)

    def close(self) -> None:
        self.screen.show(HudState(label=self._state.label, waiting=True, keys=self.screen.keys,
                                  instructions=self._state.instructions, message=self._state.message))  # fmt: skip


class SceneWhileWaiting:
    """An ``Experimenter`` that shows the participant the next attempt's scene while ``experimenter`` is asked
    to start it. scene_of(step): the step's scene; instructions_of(step): its task's instruction."""

    def __init__(
        self,
        experimenter: Experimenter,
        screen: ParticipantScreen,
        scene_of: Callable[[Step], Scene],
        instructions_of: Callable[[Step], str],
    ) -> None:
        self.experimenter = experimenter
        self.screen = screen
        self.scene_of = scene_of
        self.instructions_of = instructions_of

    def before_attempt(self, step: Step, attempt_number: int, interrupted: int = 0) -> Decision:
        self.screen.preview(self.scene_of(step), step.label, self.instructions_of(step))
        return self.experimenter.before_attempt(step, attempt_number, interrupted)

    def after_failure(self, step: Step, result: AttemptResult, can_retry: bool) -> Decision:
        return self.experimenter.after_failure(step, result, can_retry)
