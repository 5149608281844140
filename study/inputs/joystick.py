"""The Xbox 360 controller through pygame's joystick module (SDL).

pygame is imported only when the device opens, so the rest of the application never pays for it. SDL needs
its video subsystem for event pumping; with no display (a lab machine over SSH, CI) the dummy video driver
is used, which still delivers joystick events.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

from study.errors import UserError
from study.inputs.base import N_AXES, N_BUTTONS, TRIGGER_RELEASED, InputDevice
from vosa.joystick import JoystickState

# The real arm refuses --input keyboard (run.py), so the keyboard is offered for the simulation only.
NO_CONTROLLER = "no game controller found; plug one in (in the simulation, --world sim, --input keyboard works too)"


def _import_pygame() -> ModuleType:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # With --gui the focused window is the participant's, another process's: SDL must not drop the
    # controller's events for want of focus.
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - pygame is a dependency
        raise UserError("pygame is not installed; install it (pip install pygame) to use a controller") from exc
    return pygame


class JoystickDevice(InputDevice):
    """The first (or ``index``-th) game controller SDL sees, read as raw Xbox 360 axes and buttons.

    Hot-unplug: a ``JOYDEVICEREMOVED`` event for this controller, or the joystick module shutting down,
    makes every later ``read`` return ``JoystickState(connected=False)``; the trial loop then stops the arm.
    ``pygame_module`` lets tests substitute a double that follows pygame's API.
    """

    def __init__(self, index: int = 0, *, pygame_module: ModuleType | Any | None = None) -> None:
        self.index = index
        self._pg = pygame_module
        self._joystick: Any = None
        self._instance_id: int | None = None
        self._connected = False
        self.name = "Xbox 360 controller"

    def open(self) -> None:
        pg = self._pg if self._pg is not None else _import_pygame()
        self._pg = pg
        # The event queue lives in SDL's video subsystem; without it event.pump() raises.
        pg.display.init()
        pg.joystick.init()
        if pg.joystick.get_count() <= self.index:
            raise UserError(NO_CONTROLLER)
        joystick = pg.joystick.Joystick(self.index)
        joystick.init()
        self._joystick = joystick
        self._instance_id = joystick.get_instance_id()
        self._connected = True
        self.name = f"controller {joystick.get_name()!r}"

    def read(self, now: float | None = None) -> JoystickState:
        t = 0.0 if now is None else float(now)
        pg = self._pg
        if pg is None or self._joystick is None or not self._connected:
            return JoystickState(time=t, connected=False)
        # Events must be drained every tick or SDL stops updating the joystick's state.
        for event in pg.event.get():
            if event.type == pg.JOYDEVICEREMOVED and getattr(event, "instance_id", None) == self._instance_id:
                self._connected = False
        if not self._connected or not pg.joystick.get_init() or not self._joystick.get_init():
            self._connected = False
            return JoystickState(time=t, connected=False)
        n_axes = self._joystick.get_numaxes()
        axes = [0.0] * N_AXES
        axes[2] = axes[5] = TRIGGER_RELEASED
        for i in range(min(n_axes, N_AXES)):
            axes[i] = float(self._joystick.get_axis(i))
        n_buttons = self._joystick.get_numbuttons()
        buttons = [False] * N_BUTTONS
        for i in range(min(n_buttons, N_BUTTONS)):
            buttons[i] = bool(self._joystick.get_button(i))
        return JoystickState(axes=tuple(axes), buttons=tuple(buttons), time=t, connected=True)

    def close(self) -> None:
        if self._joystick is not None:
            try:
                self._joystick.quit()
            finally:
                self._joystick = None
                self._connected = False
