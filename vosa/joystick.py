"""The joystick mapping (design 1.7): raw controller axes and buttons -> the human's command.

Every input device (the Xbox 360 controller, the keyboard, a scripted replay, the simulated operator)
produces a ``JoystickState`` in the controller's own terms; this module alone turns it into a
``HumanCommand``, so modes, dead zone and gripper logic are the same whoever holds the stick.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from vosa.arrays import FloatArray, norm


@dataclass(frozen=True)
class JoystickState:
    """Raw controller state as SDL reports it.

    axes: each in [-1, 1]; for the Xbox 360 layout, 0 = left stick x (right +), 1 = left stick y (down +),
    2 = left trigger, 5 = right trigger (-1 released, +1 fully pressed). buttons: pressed flags by index
    (Xbox 360 layout: 0 A, 1 B, 2 X, 3 Y). time: seconds on the input device's clock.
    connected: False once the device is lost (the trial loop stops the arm).
    """

    axes: tuple[float, ...] = (0.0, 0.0, -1.0, 0.0, 0.0, -1.0)
    buttons: tuple[bool, ...] = (False,) * 11
    time: float = 0.0
    connected: bool = True


class ControlMode(enum.Enum):
    """Which axes the left stick drives: x-y (up/down -> x, left/right -> y) or z (up/down -> z)."""

    XY = "xy"
    Z = "z"


class GripperAction(enum.Enum):
    NONE = "none"
    CLOSE = "close"
    OPEN = "open"


@dataclass(frozen=True, eq=False)
class HumanCommand:
    """The human's command this tick.

    direction: (3,) in the base frame, unit length (or zero) when normalisation is on, else the raw
    dead-zoned deflection (norm <= 1). mode: the control mode after this tick. mode_switched: B was
    pressed this tick. gripper: a trigger crossed its threshold this tick. home: Y was pressed this tick
    (honoured only with the gripper open).
    """

    direction: FloatArray = field(default_factory=lambda: np.zeros(3))
    mode: ControlMode = ControlMode.XY
    mode_switched: bool = False
    gripper: GripperAction = GripperAction.NONE
    home: bool = False

    @property
    def magnitude(self) -> float:
        """||u_h||: 0 or 1 with normalisation on."""
        direction = self.direction
        if isinstance(direction, np.ndarray) and direction.dtype == np.float64 and direction.ndim == 1:
            return norm(direction)  # np.linalg.norm's value; the loop asks every tick
        return float(np.linalg.norm(direction))


class DeadZone(enum.Enum):
    """How the dead zone applies: per axis (each axis under the threshold is zero, the authors' reading) or
    radially (the stick vector under the threshold in norm is zero)."""

    AXIS = "axis"
    RADIAL = "radial"


@dataclass(frozen=True)
class JoystickLayout:
    """Where a controller reports what, and how the stick becomes a direction (design 1.7).

    Indices are SDL's (pygame) axes and buttons. Signs (each +1 or -1) take an SDL axis to the base frame:
    SDL reports the left stick's y axis down-positive and its x axis right-positive, so the defaults (all -1)
    make stick up -> +x (forward, away from the base) and stick left -> +y (the base's left) in the x-y mode,
    stick up -> +z in the z mode: the view of a user who stands behind the base looking along +x, as in the
    authors' set-up (their ROS driver reports up and left as positive, and they map axis 1 -> x, axis 0 -> y).
    A user facing the robot from across the table flips ``x_sign`` and ``y_sign``.

    dead_zone: deflections under it count as zero (0.05, the authors'); ``dead_zone_mode`` per axis (default)
    or radial. trigger_threshold: a trigger counts as fully pressed when its value mapped from SDL's -1..1
    (released -1) to 0..1 exceeds it. normalise: the non-zero stick vector is scaled to unit length (the
    authors' choice); off, the dead-zoned deflection is kept with its norm capped at 1.
    z_gain_open / z_gain_closed: the authors' amplification of the z component before normalising (they used
    3 with the gripper open, 15 closed, in two tasks); 1 (off) by default. In the z mode the stick drives z
    alone, so once the vector is normalised a gain changes nothing; it matters only with ``normalise`` off,
    where it saturates small deflections.
    """

    axis_stick_x: int = 0
    axis_stick_y: int = 1
    axis_left_trigger: int = 2
    axis_right_trigger: int = 5
    button_a: int = 0
    button_b: int = 1
    button_x: int = 2
    button_y: int = 3
    x_sign: float = -1.0
    y_sign: float = -1.0
    z_sign: float = -1.0
    dead_zone: float = 0.05
    dead_zone_mode: DeadZone = DeadZone.AXIS
    trigger_threshold: float = 0.9
    normalise: bool = True
    z_gain_open: float = 1.0
    z_gain_closed: float = 1.0

    def __post_init__(self) -> None:
        # A configuration file gives the mode as text ("axis" / "radial"); DeadZone(member) is the member.
        try:
            object.__setattr__(self, "dead_zone_mode", DeadZone(self.dead_zone_mode))
        except ValueError:
            raise ValueError(
                f"JoystickLayout.dead_zone_mode must be 'axis' or 'radial', got {self.dead_zone_mode!r}"
            ) from None
        for name in ("x_sign", "y_sign", "z_sign"):
            if getattr(self, name) not in (1.0, -1.0):
                raise ValueError(f"JoystickLayout.{name} must be +1 or -1, got {getattr(self, name)!r}")
        if not 0.0 <= self.dead_zone < 1.0:
            raise ValueError(f"JoystickLayout.dead_zone must lie in [0, 1), got {self.dead_zone!r}")
        if not 0.0 < self.trigger_threshold < 1.0:
            raise ValueError(f"JoystickLayout.trigger_threshold must lie in (0, 1), got {self.trigger_threshold!r}")
        if self.z_gain_open <= 0.0 or self.z_gain_closed <= 0.0:
            raise ValueError("JoystickLayout.z_gain_open and z_gain_closed must be positive")

    # Cached (the mapping checks every state against them): a frozen dataclass's cached_property writes the
    # instance's __dict__ directly, leaving the fields, equality and hashing as they are.
    @functools.cached_property
    def min_axes(self) -> int:
        """How many axes a state must report for this layout."""
        return 1 + max(self.axis_stick_x, self.axis_stick_y, self.axis_left_trigger, self.axis_right_trigger)

    @functools.cached_property
    def min_buttons(self) -> int:
        """How many buttons a state must report for this layout."""
        return 1 + max(self.button_a, self.button_b, self.button_x, self.button_y)


XBOX360_LAYOUT = JoystickLayout()
"""The Xbox 360 controller on Linux through SDL: left stick axes 0 (x) and 1 (y, down +), LT axis 2, RT axis 5,
buttons A 0, B 1, X 2, Y 3."""


def _trigger_pressed(state: JoystickState, axis: int, layout: JoystickLayout) -> bool:
    # SDL reports a trigger from -1 (released) to +1 (pressed); 0..1 is what "fully pressed" is judged on.
    return (state.axes[axis] + 1.0) * 0.5 > layout.trigger_threshold


def _button(state: JoystickState, index: int) -> bool:
    return bool(state.buttons[index])


def _check_state(state: JoystickState, layout: JoystickLayout) -> None:
    if len(state.axes) < layout.min_axes or len(state.buttons) < layout.min_buttons:
        raise ValueError(
            f"joystick state has {len(state.axes)} axes and {len(state.buttons)} buttons; the layout needs at "
            f"least {layout.min_axes} axes and {layout.min_buttons} buttons"
        )


def stick_direction(
    state: JoystickState, mode: ControlMode, layout: JoystickLayout = XBOX360_LAYOUT, gripper_closed: bool = False
) -> FloatArray:
    """The left stick as a (3,) base-frame direction in ``mode``: dead zone, z gain, then normalisation.

    x-y mode: stick up/down -> x, left/right -> y; z mode: up/down -> z (left/right ignored). Unit length or
    zero with ``layout.normalise``; else norm <= 1. Unitless.
    """
    sx = float(state.axes[layout.axis_stick_x])
    sy = float(state.axes[layout.axis_stick_y])
    dz = layout.dead_zone
    if layout.dead_zone_mode is DeadZone.AXIS:
        sx = 0.0 if abs(sx) < dz else sx
        sy = 0.0 if abs(sy) < dz else sy
    elif sx * sx + sy * sy < dz * dz:
        sx = sy = 0.0
    if mode is ControlMode.XY:
        v = np.array([layout.x_sign * sy, layout.y_sign * sx, 0.0])
    else:
        gain = layout.z_gain_closed if gripper_closed else layout.z_gain_open
        v = np.array([0.0, 0.0, layout.z_sign * sy * gain])
    n = math.sqrt(v.dot(v))  # np.sqrt(v @ v)'s value: the same dot product, the same correctly rounded root
    if n == 0.0:
        return v
    if layout.normalise or n > 1.0:
        v /= n
    return v


def map_joystick(
    state: JoystickState,
    previous: JoystickState | None,
    mode: ControlMode,
    layout: JoystickLayout = XBOX360_LAYOUT,
    gripper_closed: bool = False,
) -> HumanCommand:
    """Design 1.7 as a pure function: this tick's ``HumanCommand`` from the raw state and the previous one.

    previous: last tick's state (None on the first tick: nothing held counts as a new press, so a button
    held at start-up does not fire). mode: the mode before this tick. gripper_closed: the gripper's state,
    for the z gain only. B toggles the mode on its press edge (the direction is then read in the new mode);
    the left trigger fully pressed closes on its press edge, the right trigger opens; both on the same tick
    cancel out. Y's press edge sets ``home`` (the policy honours it only with the gripper open).
    A disconnected state gives a zero command with the mode unchanged.
    """
    if not state.connected:
        return HumanCommand(direction=np.zeros(3), mode=mode)
    _check_state(state, layout)
    if previous is not None and previous.connected:
        _check_state(previous, layout)
        prev = previous
    else:
        prev = state  # no edges on the first tick or after a reconnect

    # A press edge: pressed now, not the tick before.
    switched = _button(state, layout.button_b) and not _button(prev, layout.button_b)
    if switched:
        mode = ControlMode.Z if mode is ControlMode.XY else ControlMode.XY
    left, right = layout.axis_left_trigger, layout.axis_right_trigger
    close = _trigger_pressed(state, left, layout) and not _trigger_pressed(prev, left, layout)
    open_ = _trigger_pressed(state, right, layout) and not _trigger_pressed(prev, right, layout)
    gripper = GripperAction.NONE
    if close and not open_:
        gripper = GripperAction.CLOSE
    elif open_ and not close:
        gripper = GripperAction.OPEN
    home = _button(state, layout.button_y) and not _button(prev, layout.button_y)
    return HumanCommand(
        direction=stick_direction(state, mode, layout, gripper_closed),
        mode=mode,
        mode_switched=switched,
        gripper=gripper,
        home=home,
    )


class JoystickMapper:
    """``map_joystick`` with its state kept: the mode and the previous tick's raw state.

    mapper = JoystickMapper(); cmd = mapper.map(device.read(), gripper_closed=obs.gripper_closed) each tick;
    ``reset()`` at the start of every attempt (back to the x-y mode, no held buttons remembered).
    """

    def __init__(self, layout: JoystickLayout = XBOX360_LAYOUT, mode: ControlMode = ControlMode.XY) -> None:
        self.layout = layout
        self._initial_mode = mode
        self.mode = mode
        self._previous: JoystickState | None = None

    def reset(self, mode: ControlMode | None = None) -> None:
        """Forget the previous state; set the mode (the initial one by default)."""
        self.mode = self._initial_mode if mode is None else mode
        self._previous = None

    def map(self, state: JoystickState, gripper_closed: bool = False) -> HumanCommand:
        """This tick's command; updates the mode and remembers ``state`` for the next tick's edges."""
        command = map_joystick(state, self._previous, self.mode, self.layout, gripper_closed)
        self.mode = command.mode
        self._previous = state if state.connected else None
        return command
