"""The simulated participant's hand on the controller: what the stick, the triggers and the buttons do.

``Stick`` produces the Xbox 360 controller's raw ``JoystickState`` through a ``JoystickLayout`` (it inverts the
layout's stick frame, so a lab's mirrored layout is handled too): a push in a base-frame direction in the
current mode, with its autocorrelated angular error (``direction_noise_rad``, time constant
``NOISE_TIME_CONSTANT_S``); momentary presses (pressed on one read, released on the next, so the mapper sees an
edge); the pauses it holds the stick still (after a switch, while it looks); an overshoot it is carrying out.

Units: base-frame unit directions (x forward, y left, z up); seconds on the world's clock; radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from study.inputs.base import N_AXES, N_BUTTONS, TRIGGER_PRESSED, TRIGGER_RELEASED
from study.simulated.view import Clock
from vosa.joystick import ControlMode, JoystickLayout, JoystickState

NOISE_TIME_CONSTANT_S = 0.5  # correlation time of the angular stick error


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to length 1 (zeros for a zero vector)."""
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


def mode_axes(mode: ControlMode) -> np.ndarray:
    """(3,) the base-frame axes a push moves along in ``mode`` (1) and those it cannot (0)."""
    return np.array([1.0, 1.0, 0.0]) if mode is ControlMode.XY else np.array([0.0, 0.0, 1.0])


class Stick:
    """The controller in its hand for one attempt.

    layout: the controller layout. clock: the attempt's clock (its ``now``, s, stamps each state). counts:
    the attempt's counters (``study.simulated.experience.COUNTERS``) it adds its presses and deflected ticks
    to. rng: the attempt's noise stream. noise_sd_rad: the standard deviation of its angular error.

    State: ``mode`` (the mode it believes the mapper is in; every attempt starts in x-y, as
    ``JoystickMapper.reset``), ``hold_until`` (s: a neutral stick until then), ``pending_release`` (a press
    to release on the next read), ``overshoot_until`` / ``overshoot_dir`` (an overshoot it carries out),
    ``last_command`` ((3,) the base-frame direction of its last push; zeros: hands off) and ``last_axes``
    (the stick deflection of the last push, held through button presses).
    """

    def __init__(self, layout: JoystickLayout, clock: Clock, counts: dict[str, int], rng: np.random.Generator,
                 noise_sd_rad: float) -> None:
        self.layout = layout
        self.clock = clock
        self.counts = counts
        self.rng = rng
        self.noise_sd_rad = noise_sd_rad
        self.mode = ControlMode.XY
        self.hold_until = -math.inf
        self.pending_release = False
        self.overshoot_until = -math.inf
        self.overshoot_dir = np.zeros(3)
        self.noise_angle = 0.0
        self.last_command = np.zeros(3)
        self.last_axes = (0.0, 0.0)

    def state(self, stick: tuple[float, float] = (0.0, 0.0), *, lt: bool = False, rt: bool = False,
              buttons: Sequence[int] = ()) -> JoystickState:
        """The raw controller state with the stick at ``stick`` (SDL axes), the triggers and ``buttons`` held."""
        n_axes = max(N_AXES, self.layout.min_axes)
        n_buttons = max(N_BUTTONS, self.layout.min_buttons)
        axes = [0.0] * n_axes
        axes[self.layout.axis_stick_x] = float(np.clip(stick[0], -1.0, 1.0))
        axes[self.layout.axis_stick_y] = float(np.clip(stick[1], -1.0, 1.0))
        axes[self.layout.axis_left_trigger] = TRIGGER_PRESSED if lt else TRIGGER_RELEASED
        axes[self.layout.axis_right_trigger] = TRIGGER_PRESSED if rt else TRIGGER_RELEASED
        pressed = [False] * n_buttons
        for b in buttons:
            pressed[b] = True
        return JoystickState(axes=tuple(axes), buttons=tuple(pressed), time=self.clock.now, connected=True)

    def neutral(self) -> JoystickState:
        """Hands off: the stick centred, nothing pressed."""
        self.last_command = np.zeros(3)
        return self.state()

    def hold(self) -> JoystickState:
        """The stick kept where it was (a button or trigger released, the thumb still on the stick)."""
        self.counts["active_ticks"] += 1
        return self.state(self.last_axes)

    def press(self, *, lt: bool = False, rt: bool = False, button: int | None = None,
              keep_stick: bool = False) -> JoystickState:
        """A momentary press: this read pressed, the next one released (so the mapper sees an edge).
        keep_stick: closing (LT) with the thumb still on the stick, where it last pushed."""
        self.pending_release = True
        if lt and keep_stick and np.any(self.last_command):
            self.counts["gripper_presses"] += 1
            self.counts["active_ticks"] += 1
            return self.state(self.last_axes, lt=True)
        self.last_command = np.zeros(3)
        if button is not None:
            if button == self.layout.button_b:
                self.counts["mode_switches"] += 1
            elif button == self.layout.button_y:
                self.counts["home_presses"] += 1
            return self.state(buttons=(button,))
        self.counts["gripper_presses"] += 1
        return self.state(lt=lt, rt=rt)

    def push(self, direction: np.ndarray, mode: ControlMode, deflection: float = 1.0) -> JoystickState:
        """The stick deflection that drives base-frame ``direction`` in ``mode``, with its angular error."""
        lay = self.layout
        if mode is ControlMode.XY:
            # stick_direction: x = x_sign * stick_y, y = y_sign * stick_x
            sx, sy = direction[1] * lay.y_sign, direction[0] * lay.x_sign
        else:
            sx, sy = 0.0, direction[2] * lay.z_sign
        vec = np.array([sx, sy])
        norm = float(np.linalg.norm(vec))
        if norm < 1e-9:
            return self.neutral()
        vec /= norm
        c, s = math.cos(self.noise_angle), math.sin(self.noise_angle)
        vec = np.array([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1]]) * deflection
        self.last_command = self.base_direction(vec, mode)
        self.last_axes = (float(vec[0]), float(vec[1]))
        self.counts["active_ticks"] += 1
        return self.state(self.last_axes)

    def push_and_press(self, direction: np.ndarray, mode: ControlMode, button: int) -> JoystickState:
        """A push in ``mode`` with ``button`` pressed on the same read (released on the next)."""
        state = self.push(direction, mode)
        self.pending_release = True
        if button == self.layout.button_b:
            self.counts["mode_switches"] += 1
        buttons = list(state.buttons)
        buttons[button] = True
        return JoystickState(axes=state.axes, buttons=tuple(buttons), time=state.time)

    def base_direction(self, stick: np.ndarray, mode: ControlMode) -> np.ndarray:
        """The base-frame unit direction the layout makes of ``stick`` (its own expectation of the motion)."""
        lay = self.layout
        if mode is ControlMode.XY:
            v = np.array([lay.x_sign * stick[1], lay.y_sign * stick[0], 0.0])
        else:
            v = np.array([0.0, 0.0, lay.z_sign * stick[1]])
        return unit(v)

    def advance_noise(self, dt: float) -> None:
        """Move the angular error on by ``dt`` seconds (AR(1), time constant NOISE_TIME_CONSTANT_S)."""
        rho = math.exp(-max(dt, 1e-3) / NOISE_TIME_CONSTANT_S)
        sd = self.noise_sd_rad
        self.noise_angle = rho * self.noise_angle + math.sqrt(1.0 - rho * rho) * sd * float(
            self.rng.standard_normal()
        )
