"""The input-device contract: every device yields the Xbox 360 controller's raw ``JoystickState``.

Like robosuite's ``Device``: one small abstract class, one file per device. The trial loop depends on this
interface only; ``vosa.joystick`` alone turns a ``JoystickState`` into a ``HumanCommand``, so every device
(the real controller, the keyboard, a scripted replay, the simulated operator) gets the same modes, dead zone
and gripper logic.

Axis and button indices follow SDL's Xbox 360 layout (see ``vosa.joystick.JoystickState``): axis 0 = left
stick x (right +), axis 1 = left stick y (down +), axis 2 = left trigger, axis 5 = right trigger (-1 released,
+1 fully pressed); buttons 0 A, 1 B, 2 X, 3 Y.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

from vosa.joystick import JoystickState

if TYPE_CHECKING:
    from study.worlds.base import Observation
    from study.worlds.task_judge import GroundTruth
    from vosa.assistance import Diagnostics

AXIS_STICK_X = 0
AXIS_STICK_Y = 1
AXIS_LEFT_TRIGGER = 2
AXIS_RIGHT_TRIGGER = 5
N_AXES = 6
N_BUTTONS = 11
BUTTONS = {"A": 0, "B": 1, "X": 2, "Y": 3}
TRIGGER_RELEASED = -1.0
TRIGGER_PRESSED = 1.0


def xbox_state(
    stick: tuple[float, float] = (0.0, 0.0),
    *,
    left_trigger: bool = False,
    right_trigger: bool = False,
    pressed: frozenset[str] | set[str] = frozenset(),
    time: float = 0.0,
    connected: bool = True,
) -> JoystickState:
    """The ``JoystickState`` an Xbox 360 controller reports for this stick, triggers and buttons.

    stick: (x, y) left-stick deflection in SDL's convention, each in [-1, 1]: x right +, y down + (so
    (0, -1) is full up, which drives +x in the x-y mode). left_trigger / right_trigger: fully pressed
    (close / open the gripper). pressed: button names from ``BUTTONS`` ("A", "B", "X", "Y") held down.
    time: seconds on the device's clock.
    """
    axes = [0.0] * N_AXES
    axes[AXIS_STICK_X] = float(min(1.0, max(-1.0, stick[0])))
    axes[AXIS_STICK_Y] = float(min(1.0, max(-1.0, stick[1])))
    axes[AXIS_LEFT_TRIGGER] = TRIGGER_PRESSED if left_trigger else TRIGGER_RELEASED
    axes[AXIS_RIGHT_TRIGGER] = TRIGGER_PRESSED if right_trigger else TRIGGER_RELEASED
    buttons = [False] * N_BUTTONS
    for name in pressed:
        buttons[BUTTONS[name]] = True
    return JoystickState(axes=tuple(axes), buttons=tuple(buttons), time=time, connected=connected)


class InputDevice(abc.ABC):
    """A source of controller states for the trial loop.

    Use as a context manager (``with device: ...``) or call ``open()`` / ``close()``; ``read()`` is called once
    per control tick and must not block. ``now`` is the world's clock in seconds (the simulated clock in
    simulation), which scripted devices key their events on; live devices may ignore it.
    Once the device is lost, ``read`` returns a state with ``connected=False`` (it never raises for that).
    Before every ``read`` the trial loop calls ``observe`` with what the world shows; a person's device ignores
    it, the simulated operator steers by it.
    """

    name: str = "input device"

    @abc.abstractmethod
    def open(self) -> None:
        """Acquire the device; raise ``study.errors.UserError`` (one line) when it is not there."""

    @abc.abstractmethod
    def read(self, now: float | None = None) -> JoystickState:
        """The controller state at this tick (``now``: seconds on the world's clock, or None)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device. Idempotent."""

    def observe(  # noqa: B027 - a hook whose default is to do nothing, not a forgotten abstract method
        self, observation: Observation, ground_truth: GroundTruth | None, diagnostics: Diagnostics | None
    ) -> None:
        """See the world before this tick's ``read``; nothing by default (a person at a controller sees the table).

        observation: the world's last ``Observation`` (world clock in seconds, positions in metres, base frame).
        ground_truth: ``World.ground_truth()`` (None where the world has none, the real robot). diagnostics: the
        assistance policy's diagnostics of the previous tick (None on an attempt's first tick).
        """

    def __enter__(self) -> InputDevice:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
