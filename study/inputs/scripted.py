"""Replays a file of timed controller events: for tests, demos and scripted sessions.

Two equivalent formats, chosen by the file's extension.

Text (any extension but ``.jsonl``): one event per line, ``<time_s>, <action>`` (a comma or blanks between
the two); ``#`` starts a comment; an
optional first line ``time_s,action`` is a header::

    time_s, action
    0.0,  stick=(0,-1)      # full up: +x in the x-y mode
    4.5,  release           # stick back to centre
    5.0,  press=B           # toggle to the z mode
    5.2,  stick=(0,1)       # down: -z in the z mode
    8.0,  close             # left trigger: close the gripper
    9.0,  open              # right trigger: open it
    9.5,  home              # Y: return to the sensing pose
    12.0, unplug            # the controller is lost from here on

JSON lines (``.jsonl``): one object per line with ``time_s`` and one of ``stick: [x, y]``, ``press: "B"``,
``axes: [...]``, ``buttons: [...]`` or ``action: "release" | "close" | "open" | "home" | "unplug"``.

Actions: ``stick=(x,y)`` holds the left stick at (x, y) in SDL's convention (x right +, y down +; each in
[-1, 1]) until the next stick event; ``release`` = ``stick=(0,0)``; ``press=A|B|X|Y`` presses a button for
one read; ``close`` / ``open`` fully press the left / right trigger for one read; ``home`` = ``press=Y``;
``axes=(a0,...,a5)`` / ``buttons=(0,1,...)`` hold raw SDL values; ``unplug`` disconnects the device.
Times are seconds on the clock given to ``read`` (the world's clock, 0 at the attempt's reset) and must not
decrease. Every momentary press is followed by at least one read with it released, so the mapper sees an edge
for each, even when two fall within one control tick.
"""

from __future__ import annotations

import json
import re
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.errors import UserError
from study.files import check_regular
from study.inputs.base import (
    AXIS_LEFT_TRIGGER,
    AXIS_RIGHT_TRIGGER,
    AXIS_STICK_X,
    AXIS_STICK_Y,
    BUTTONS,
    N_AXES,
    N_BUTTONS,
    TRIGGER_PRESSED,
    TRIGGER_RELEASED,
    InputDevice,
)
from vosa.joystick import JoystickState

EXPECTED = (
    "expected '<time_s>, <action>' with action stick=(x,y), release, press=A|B|X|Y, close, open, home, "
    "axes=(...), buttons=(...) or unplug"
)


@dataclass(frozen=True)
class ScriptEvent:
    """One timed event. kind: stick | axes | buttons | press | unplug; value: its payload."""

    time_s: float
    kind: str
    value: tuple[Any, ...] = ()  # floats for stick / axes, bools for buttons, the button's name for press


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_TUPLE = re.compile(r"^\(?\s*(.*?)\s*\)?$")


def _numbers(
    text: str, where: str, count: int | None = None, lo: float = -1.0, hi: float = 1.0
) -> tuple[float, ...]:
    inner = _TUPLE.match(text.strip())
    parts = [p.strip() for p in inner.group(1).split(",")] if inner and inner.group(1) else []
    if not parts or any(not re.fullmatch(_NUM, p) for p in parts):
        raise UserError(f"{where}: expected numbers like (0,-1), got {text.strip()!r}")
    values = tuple(float(p) for p in parts)
    if count is not None and len(values) != count:
        raise UserError(f"{where}: expected {count} numbers, got {len(values)}")
    if any(not lo <= v <= hi for v in values):
        raise UserError(f"{where}: expected values in [{lo:g}, {hi:g}], got {text.strip()!r}")
    return values


def _event(time_s: float, action: str, where: str) -> ScriptEvent:
    action = action.strip()
    name, _, arg = action.partition("=")
    name = name.strip().lower()
    if name == "stick" and arg:
        return ScriptEvent(time_s, "stick", _numbers(arg, where, 2))
    if name == "axes" and arg:
        values = _numbers(arg, where)
        if len(values) > N_AXES:
            raise UserError(f"{where}: expected at most {N_AXES} axes, got {len(values)}")
        return ScriptEvent(time_s, "axes", values)
    if name == "buttons" and arg:
        values = _numbers(arg, where, lo=0.0, hi=1.0)
        if len(values) > N_BUTTONS or any(v not in (0.0, 1.0) for v in values):
            raise UserError(f"{where}: expected up to {N_BUTTONS} flags of 0 or 1, got {arg.strip()!r}")
        return ScriptEvent(time_s, "buttons", tuple(bool(v) for v in values))
    if name == "press" and arg:
        button = arg.strip().upper()
        if button not in BUTTONS:
            raise UserError(f"{where}: expected press=A, B, X or Y, got {action!r}")
        return ScriptEvent(time_s, "press", (button,))
    if not arg and name in ("release", "close", "open", "home", "unplug"):
        return {
            "release": ScriptEvent(time_s, "stick", (0.0, 0.0)),
            "close": ScriptEvent(time_s, "press", ("LT",)),
            "open": ScriptEvent(time_s, "press", ("RT",)),
            "home": ScriptEvent(time_s, "press", ("Y",)),
            "unplug": ScriptEvent(time_s, "unplug"),
        }[name]
    raise UserError(f"{where}: {EXPECTED}, got {action!r}")


def _time(text: object, where: str) -> float:
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise UserError(f"{where}: expected a time in seconds, got {text!r}") from None
    if not value >= 0.0 or value == float("inf"):
        raise UserError(f"{where}: expected a time >= 0 seconds, got {text!r}")
    return value


def _json_event(obj: object, where: str) -> ScriptEvent:
    if not isinstance(obj, dict) or "time_s" not in obj:
        raise UserError(f"{where}: expected an object with time_s and one action key, got {obj!r}")
    t = _time(obj["time_s"], where)
    keys = [k for k in obj if k != "time_s"]
    if len(keys) != 1:
        raise UserError(f"{where}: expected exactly one of stick, press, axes, buttons, action; got {keys}")
    key, value = keys[0], obj[keys[0]]
    if key in ("stick", "axes", "buttons") and isinstance(value, list):
        return _event(t, f"{key}=({','.join(str(v) for v in value)})", where)
    if key == "press" and isinstance(value, str):
        return _event(t, f"press={value}", where)
    if key == "action" and isinstance(value, str):
        return _event(t, value, where)
    raise UserError(f"{where}: {EXPECTED}, got {obj!r}")


def parse_script(text: str, source: str = "<script>", jsonl: bool = False) -> list[ScriptEvent]:
    """Parse a script's text into events (sorted by time, which must not decrease); ``source`` names it in errors."""
    events: list[ScriptEvent] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        where = f"{source}:{number}"
        line = raw.strip() if jsonl else raw.split("#", 1)[0].strip()
        if not line:
            continue
        if jsonl:
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise UserError(f"{where}: expected one JSON object per line ({exc.msg})") from None
            event = _json_event(obj, where)
        else:
            # The time ends at the first comma (or blank), so "1.0, stick=(0,-1)" keeps the stick's own comma.
            match = re.fullmatch(r"([^,\s]+)\s*[,\s]\s*(.+)", line)
            if match is None:
                raise UserError(f"{where}: {EXPECTED}, got {line!r}")
            head, action = match.groups()
            if not events and head.lower() == "time_s" and action.strip().lower() == "action":
                continue
            event = _event(_time(head, where), action, where)
        if events and event.time_s < events[-1].time_s:
            previous = events[-1].time_s
            raise UserError(f"{where}: expected times that do not decrease, got {event.time_s:g} after {previous:g}")
        events.append(event)
    return events


def load_script(path: str | Path) -> list[ScriptEvent]:
    """Read and parse a script file (text, or JSON lines when it ends in ``.jsonl``)."""
    p = Path(path)
    check_regular(p, "--script")
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{p}: script file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{p}: cannot read the script file ({exc})") from None
    return parse_script(text, str(p), jsonl=p.suffix.lower() == ".jsonl")


class ScriptedDevice(InputDevice):
    """Plays ``events`` back against the clock given to ``read`` (or the wall clock since ``open`` when None).

    Each ``open`` restarts the replay from the first event, so one script serves every attempt.
    """

    def __init__(self, events: list[ScriptEvent], name: str = "scripted") -> None:
        self.events = list(events)
        self.name = name
        self._reset()

    @classmethod
    def from_file(cls, path: str | Path) -> ScriptedDevice:
        """A device replaying the script at ``path`` (see the module docstring for the format)."""
        return cls(load_script(path), name=f"script {Path(path).name}")

    def _reset(self) -> None:
        self._next = 0
        self._axes = [0.0] * N_AXES
        self._axes[AXIS_LEFT_TRIGGER] = self._axes[AXIS_RIGHT_TRIGGER] = TRIGGER_RELEASED
        self._buttons = [False] * N_BUTTONS
        self._presses: deque[str] = deque()
        self._pressed_last_read = False
        self._connected = True
        self._opened_at: float | None = None

    def open(self) -> None:
        self._reset()
        self._opened_at = time.monotonic()

    def read(self, now: float | None = None) -> JoystickState:
        if now is None:
            now = 0.0 if self._opened_at is None else time.monotonic() - self._opened_at
        t = float(now)
        while self._next < len(self.events) and self.events[self._next].time_s <= t + 1e-9:
            event = self.events[self._next]
            self._next += 1
            if event.kind == "stick":
                self._axes[AXIS_STICK_X], self._axes[AXIS_STICK_Y] = event.value
            elif event.kind == "axes":
                self._axes[: len(event.value)] = event.value
            elif event.kind == "buttons":
                self._buttons = list(event.value) + [False] * (N_BUTTONS - len(event.value))
            elif event.kind == "press":
                self._presses.append(event.value[0])
            elif event.kind == "unplug":
                self._connected = False
        if not self._connected:
            return JoystickState(time=t, connected=False)
        axes, buttons = list(self._axes), list(self._buttons)
        if self._pressed_last_read:
            self._pressed_last_read = False
        elif self._presses:
            press = self._presses.popleft()
            self._pressed_last_read = True
            if press == "LT":
                axes[AXIS_LEFT_TRIGGER] = TRIGGER_PRESSED
            elif press == "RT":
                axes[AXIS_RIGHT_TRIGGER] = TRIGGER_PRESSED
            else:
                buttons[BUTTONS[press]] = True
        return JoystickState(axes=tuple(axes), buttons=tuple(buttons), time=t, connected=True)

    def close(self) -> None:
        self._opened_at = None
