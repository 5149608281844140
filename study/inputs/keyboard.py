"""A keyboard stand-in for the Xbox 360 controller, for desks without one.

Two sources of keys: the participant's window (``run --gui``: its key-down and key-up events, passed back by
``study.screen.screen.ParticipantScreen``, a ``KeySource``), or, without a window, the terminal.

Keys (``KEY_LEGEND``; also in docs/experimenter-guide.md, "The keyboard instead of a controller"):

- arrow keys or W A S D: the left stick (up / left / down / right). In the window the stick is held exactly
  from key-down to key-up (a tap between two control ticks still moves the arm for one tick). A terminal
  sends no key-up, only the key's auto-repeat, so there a key holds the stick for ``hold_s`` seconds after its
  last repeat; keep the key down to keep moving. Up and down share one axis, left and right the other, so two
  keys make a diagonal.
- I J K L or Shift + arrow: one fine step (up / left / down / right): the stick held for just long enough,
  on the world's clock, to move 1 cm at the protocol's speed (``FINE_STEP_M``; 0.2 s at 5 cm/s). Each press
  is one step; presses queue.
- b: the B button (toggle x-y / z mode); c: the left trigger (close the gripper); o: the right trigger
  (open it); h: the Y button (home, with the gripper open).

Without a window, the terminal is put in cbreak mode (keys arrive unbuffered and unechoed; Ctrl-C still
interrupts) while the device is open, and restored on close, also after an exception. Keys still waiting in
the terminal when the device opens or closes are discarded (``discard_pending_input``), so a held arrow key
never spills into the next prompt or a questionnaire answer.
"""

from __future__ import annotations

import collections
import os
import select
import sys
import termios
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TextIO

from study.errors import UserError
from study.inputs.base import InputDevice, xbox_state
from vosa.joystick import JoystickState

# A terminal's auto-repeat starts about 0.5 s after the first key-down and then repeats at about 30 Hz, so the
# hold must bridge that first gap or a held key would stutter.
DEFAULT_HOLD_S = 0.6
FINE_STEP_M = 0.01
DEFAULT_SPEED_M_S = 0.05
KEY_LEGEND = ("keys: arrows / W A S D move (hold)   I J K L or Shift+arrow: 1 cm step   "
              "B: x-y / z mode   C: close   O: open   H: home")  # fmt: skip

_UP, _DOWN, _LEFT, _RIGHT = (1, -1.0), (1, 1.0), (0, -1.0), (0, 1.0)
# key -> (axis index in the stick tuple, value in SDL's convention: y down +)
_STICK_KEYS: dict[bytes, tuple[int, float]] = {
    b"\x1b[A": _UP, b"\x1bOA": _UP, b"w": _UP, b"W": _UP,
    b"\x1b[B": _DOWN, b"\x1bOB": _DOWN, b"s": _DOWN, b"S": _DOWN,
    b"\x1b[D": _LEFT, b"\x1bOD": _LEFT, b"a": _LEFT, b"A": _LEFT,
    b"\x1b[C": _RIGHT, b"\x1bOC": _RIGHT, b"d": _RIGHT, b"D": _RIGHT,
}  # fmt: skip
_FINE_KEYS: dict[bytes, tuple[int, float]] = {
    b"i": _UP, b"I": _UP, b"\x1b[1;2A": _UP,
    b"k": _DOWN, b"K": _DOWN, b"\x1b[1;2B": _DOWN,
    b"j": _LEFT, b"J": _LEFT, b"\x1b[1;2D": _LEFT,
    b"l": _RIGHT, b"L": _RIGHT, b"\x1b[1;2C": _RIGHT,
}  # fmt: skip
_PRESS_KEYS: dict[bytes, str] = {
    b"b": "B", b"B": "B", b"h": "Y", b"H": "Y", b"c": "close", b"C": "close", b"o": "open", b"O": "open",
}  # fmt: skip


# The window's keys by pygame's key names (``pygame.key.name``); Shift turns an arrow into a fine step, as in
# the terminal.
_WINDOW_STICK_KEYS: dict[str, tuple[int, float]] = {
    "up": _UP, "w": _UP, "down": _DOWN, "s": _DOWN, "left": _LEFT, "a": _LEFT, "right": _RIGHT, "d": _RIGHT,
}  # fmt: skip
_WINDOW_FINE_KEYS: dict[str, tuple[int, float]] = {"i": _UP, "k": _DOWN, "j": _LEFT, "l": _RIGHT}
_WINDOW_ARROWS = ("up", "down", "left", "right")
_WINDOW_PRESS_KEYS: dict[str, str] = {"b": "B", "h": "Y", "c": "close", "o": "open"}


@dataclass(frozen=True)
class KeyEvent:
    """One key event of the participant's window. key: pygame's key name ("up", "w", "left shift"); down:
    key-down (True) or key-up; shift: a Shift key was held; time: ``time.monotonic()`` seconds when the window
    received it. An event with key "" (``FOCUS_LOST``) says the window lost the keyboard: every key counts as up."""

    key: str
    down: bool
    shift: bool = False
    time: float = 0.0


FOCUS_LOST = ""


class KeySource(Protocol):
    """Where the window's key events come from (``study.screen.screen.ParticipantScreen``)."""

    def key_events(self) -> list[KeyEvent]:
        """The events received since the last call, oldest first (never blocks)."""
        ...


def discard_pending_input(fd: int) -> None:
    """Throw away what was typed on terminal ``fd`` and not read yet (nothing happens if it is no terminal)."""
    if os.isatty(fd):
        termios.tcflush(fd, termios.TCIFLUSH)


def _escape_length(buf: bytes) -> int:
    """Length of the escape sequence at the start of ``buf`` (ESC [ params final, or ESC O x); 0: incomplete."""
    if len(buf) < 2:
        return 0
    if buf[1:2] == b"O":
        return 3 if len(buf) >= 3 else 0
    if buf[1:2] != b"[":
        return 1  # a lone ESC: dropped
    for k in range(2, len(buf)):
        if 0x40 <= buf[k] <= 0x7E:  # a CSI sequence's final byte
            return k + 1
    return 0


class KeyboardDevice(InputDevice):
    """Reads keys without blocking and reports them as Xbox 360 controller states.

    window: the participant's window's key events (a ``KeySource``); None: the terminal. fd: the terminal's
    file descriptor (default: standard input); it must be a TTY (unused with a window). hold_s: seconds a
    terminal's stick key keeps the stick deflected after its last (repeated) key event. clock: wall-clock
    seconds (the hold is a property of the person's keyboard, not of the simulated clock). speed_m_s: the end
    effector's speed at full deflection (the protocol's), which sets a fine step's duration on the world's
    clock. legend_to: where the key legend is written when the device opens (None: nowhere).
    """

    def __init__(
        self,
        fd: int | None = None,
        *,
        hold_s: float = DEFAULT_HOLD_S,
        clock: Callable[[], float] = time.monotonic,
        speed_m_s: float = DEFAULT_SPEED_M_S,
        legend_to: TextIO | None = None,
        window: KeySource | None = None,
    ) -> None:
        if speed_m_s <= 0:
            raise ValueError(f"speed_m_s must be > 0, got {speed_m_s}")
        self.name = "keyboard"
        self._fd = fd
        self.hold_s = hold_s
        self.fine_step_s = FINE_STEP_M / speed_m_s
        self._clock = clock
        self._legend_to = legend_to
        self._saved: list[Any] | None = None  # termios attributes, restored on close
        self._buffer = b""
        self._stick_until = [0.0, 0.0]
        self._stick_value = [0.0, 0.0]
        self._fine: collections.deque[tuple[int, float]] = collections.deque()
        self._fine_until: float | None = None
        self._presses: collections.deque[str] = collections.deque()
        self._pressed_last_read = False
        self._window = window
        # The window's stick keys held now, and those pressed since the last read (a tap shorter than a tick
        # still moves the arm for one tick): (axis, value) -> the order it went down in (the latest wins).
        self._held: dict[tuple[int, float], int] = {}
        self._tapped: dict[tuple[int, float], int] = {}
        self._order = 0
        self._open = False

    @property
    def reads_window(self) -> bool:
        """Whether the keys come from the participant's window (else from the terminal)."""
        return self._window is not None

    def open(self) -> None:
        self._fine.clear()
        self._fine_until = None
        self._presses.clear()
        self._held.clear()
        self._tapped.clear()
        if self._window is not None:
            # A key held down as the attempt starts stays held; what was pressed and released before it is
            # not part of the attempt.
            self._take_window_events(self._window.key_events())
            self._fine.clear()
            self._presses.clear()
            self._tapped.clear()
        else:
            self._open_terminal()
        self._open = True
        if self._legend_to is not None:
            self._legend_to.write(KEY_LEGEND + "\n")
            self._legend_to.flush()

    def _open_terminal(self) -> None:
        fd = sys.stdin.fileno() if self._fd is None else self._fd
        if not os.isatty(fd):
            raise UserError("--input keyboard needs a terminal on standard input; use --input scripted for a pipe")
        self._fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        discard_pending_input(fd)
        self._buffer = b""

    def _drain(self) -> None:
        if self._window is not None:
            self._take_window_events(self._window.key_events())
            return
        assert self._fd is not None
        while select.select([self._fd], [], [], 0)[0]:
            chunk = os.read(self._fd, 1024)
            if not chunk:
                break
            self._buffer += chunk
        self._parse()

    def _parse(self) -> None:
        now = self._clock()
        buf = self._buffer
        while buf:
            if buf.startswith(b"\x1b"):
                n = _escape_length(buf)
                if n == 0:
                    break  # an escape sequence split across reads: wait for its rest
                key, buf = buf[:n], buf[n:]
            else:
                key, buf = buf[:1], buf[1:]
            if key in _STICK_KEYS:
                axis, value = _STICK_KEYS[key]
                self._stick_value[axis] = value
                self._stick_until[axis] = now + self.hold_s
            elif key in _FINE_KEYS:
                self._fine.append(_FINE_KEYS[key])
            elif key in _PRESS_KEYS:
                self._presses.append(_PRESS_KEYS[key])
        self._buffer = buf

    def _take_window_events(self, events: list[KeyEvent]) -> None:
        for event in events:
            if event.key == FOCUS_LOST:  # the window lost the keyboard: no key-up will come for what is held
                self._held.clear()
                continue
            key = event.key.lower()
            if not event.down:
                # Whatever Shift did meanwhile: a stick key's release ends its hold.
                if key in _WINDOW_STICK_KEYS:
                    self._held.pop(_WINDOW_STICK_KEYS[key], None)
            elif event.shift and key in _WINDOW_ARROWS:
                self._fine.append(_WINDOW_STICK_KEYS[key])
            elif key in _WINDOW_STICK_KEYS:
                self._order += 1
                self._held[_WINDOW_STICK_KEYS[key]] = self._tapped[_WINDOW_STICK_KEYS[key]] = self._order
            elif key in _WINDOW_FINE_KEYS:
                self._fine.append(_WINDOW_FINE_KEYS[key])
            elif key in _WINDOW_PRESS_KEYS:
                self._presses.append(_WINDOW_PRESS_KEYS[key])

    def _window_stick(self) -> tuple[float, float]:
        """The stick from the window's keys: per axis, the latest key held down (or tapped since last read)."""
        stick = [0.0, 0.0]
        latest = [0, 0]
        for direction, order in (*self._held.items(), *self._tapped.items()):
            axis, value = direction
            if order > latest[axis]:
                latest[axis], stick[axis] = order, value
        self._tapped.clear()
        return (stick[0], stick[1])

    def _fine_stick(self, t: float) -> tuple[float, float] | None:
        """The stick of the fine step under way at world time ``t`` (s), starting the next one if due."""
        if self._fine_until is not None and t >= self._fine_until - 1e-9:
            self._fine.popleft()
            self._fine_until = None
        if not self._fine:
            return None
        if self._fine_until is None:
            self._fine_until = t + self.fine_step_s
        axis, value = self._fine[0]
        stick = [0.0, 0.0]
        stick[axis] = value
        return (stick[0], stick[1])

    def read(self, now: float | None = None) -> JoystickState:
        t = 0.0 if now is None else float(now)
        if not self._open:
            return JoystickState(time=t, connected=False)
        self._drain()
        wall = self._clock()
        if self._window is not None:
            stick = self._window_stick()
        else:
            (x, y), (x_until, y_until) = self._stick_value, self._stick_until
            stick = (x if wall < x_until else 0.0, y if wall < y_until else 0.0)
        if stick == (0.0, 0.0):
            # A fine step runs on the world's clock (the simulated one in simulation), so it is 1 cm whatever
            # the pace; without a world clock, on the wall clock.
            fine = self._fine_stick(wall if now is None else t)
            stick = fine if fine is not None else stick
        press = None
        # A press is one read with the button down and then at least one with it up, so the mapper sees an edge
        # for every key, even when two presses arrive within one tick.
        if self._pressed_last_read:
            self._pressed_last_read = False
        elif self._presses:
            press = self._presses.popleft()
            self._pressed_last_read = True
        return xbox_state(
            (stick[0], stick[1]),
            left_trigger=press == "close",
            right_trigger=press == "open",
            pressed={press} if press in ("B", "Y") else set(),
            time=t,
        )

    def close(self) -> None:
        if self._open and self._window is None and self._fd is not None and self._saved is not None:
            # What was typed during the attempt and not read (a held arrow's repeats) must not reach the
            # next prompt.
            discard_pending_input(self._fd)
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        self._open = False
