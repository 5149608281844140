"""The simulated participant's hand on the controller: what the stick, the triggers and the buttons do.

``Stick`` produces the Xbox 360 controller's raw ``JoystickState`` through a ``JoystickLayout`` (it inverts the
layout's stick frame, so a lab's mirrored layout is handled too): a push in a base-frame direction in the
current mode, with its autocorrelated angular error (``direction_noise_rad``, time constant
``NOISE_TIME_CONSTANT_S``); momentary presses (pressed on one read, released on the next, so the mapper sees an
edge); the pauses it holds the stick still (after a switch, while it looks); an overshoot it is carrying out,
and the attentional lapse that makes one of a push it meant to end (``Stick.lapse``).

Units: base-frame unit directions (x forward, y left, z up); seconds on the world's clock; radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from study.inputs.base import N_AXES, N_BUTTONS, TRIGGER_PRESSED, TRIGGER_RELEASED
from study.simulated.view import Clock
from vosa.arrays import any_nonzero, norm
from vosa.joystick import ControlMode, JoystickLayout, JoystickState

NOISE_TIME_CONSTANT_S = 0.5  # correlation time of the angular stick error
# A lapse's length is lognormal (reaction and lapse times have a long right tail: Luce 1986) about the
# population's lapse_median_s: log-sd 0.6 puts 90 % of lapses within 0.37-2.7 x the median; none over LAPSE_MAX_S.
LAPSE_LOG_SD = 0.6
LAPSE_MAX_S = 5.0


def _constant(values: tuple[float, ...]) -> np.ndarray:
    # Shared by every caller, so read-only: a caller writing into it would raise instead of changing the others'.
    a = np.array(values)
    a.setflags(write=False)
    return a


_XY_AXES = _constant((1.0, 1.0, 0.0))
_Z_AXES = _constant((0.0, 0.0, 1.0))
HANDS_OFF = _constant((0.0, 0.0, 0.0))
"""(3,) the command of a hand off the stick (read-only: ``Stick.last_command`` is replaced, never written)."""


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` (1-D float64) scaled to length 1 (zeros for a zero vector)."""
    n = norm(v)
    return v / n if n > 1e-12 else np.zeros_like(v)


def mode_axes(mode: ControlMode) -> np.ndarray:
    """(3,) the base-frame axes a push moves along in ``mode`` (1) and those it cannot (0); read-only."""
    return _XY_AXES if mode is ControlMode.XY else _Z_AXES


class Stick:
    """The controller in its hand for one attempt.

    layout: the controller layout. clock: the attempt's clock (its ``now``, s, stamps each state). counts:
    the attempt's counters (``study.simulated.experience.COUNTERS``) it adds its presses and deflected ticks
    to. rng: the attempt's noise stream. noise_sd_rad: the standard deviation of its angular error.
    lapse_probability / lapse_median_s: its attentional lapses (``OperatorParams``); lapse_rng: their own noise
    stream (so the attempt's noise stays the person's), needed only when the probability is above 0.

    State: ``mode`` (the mode it believes the mapper is in; every attempt starts in x-y, as
    ``JoystickMapper.reset``), ``hold_until`` (s: a neutral stick until then), ``pending_release`` (a press
    to release on the next read), ``overshoot_until`` / ``overshoot_dir`` (an overshoot it carries out),
    ``last_command`` ((3,) the base-frame direction of its last push; zeros: hands off) and ``last_axes``
    (the stick deflection of the last push, held through button presses).
    """

    def __init__(self, layout: JoystickLayout, clock: Clock, counts: dict[str, int], rng: np.random.Generator,
                 noise_sd_rad: float, *, lapse_probability: float = 0.0, lapse_median_s: float = 1.0,
                 lapse_rng: np.random.Generator | None = None) -> None:
        self.layout = layout
        self.clock = clock
        self.counts = counts
        self.rng = rng
        self.noise_sd_rad = noise_sd_rad
        self.lapse_probability = lapse_probability
        self.lapse_median_s = lapse_median_s
        self.lapse_rng = lapse_rng
        self.lapses = 0  # lapses so far this attempt (for tests and diagnosis; not an experience counter)
        self.mode = ControlMode.XY
        self.hold_until = -math.inf
        self.pending_release = False
        self.overshoot_until = -math.inf
        self.overshoot_dir = HANDS_OFF
        self.noise_angle = 0.0
        self.last_command = HANDS_OFF
        self.last_axes = (0.0, 0.0)
        # What every state of this layout shares (the state is built every tick): the axes it does not use, and
        # no button pressed.
        self._idle_axes = [0.0] * max(N_AXES, layout.min_axes)
        self._no_buttons = (False,) * max(N_BUTTONS, layout.min_buttons)

    def state(self, stick: tuple[float, float] = (0.0, 0.0), *, lt: bool = False, rt: bool = False,
              buttons: Sequence[int] = ()) -> JoystickState:
        """The raw controller state with the stick at ``stick`` (SDL axes), the triggers and ``buttons`` held."""
        lay = self.layout
        axes = self._idle_axes.copy()
        # min/max clip a float as np.clip does (NaN passes through both), at a tenth of its cost.
        axes[lay.axis_stick_x] = min(max(float(stick[0]), -1.0), 1.0)
        axes[lay.axis_stick_y] = min(max(float(stick[1]), -1.0), 1.0)
        axes[lay.axis_left_trigger] = TRIGGER_PRESSED if lt else TRIGGER_RELEASED
        axes[lay.axis_right_trigger] = TRIGGER_PRESSED if rt else TRIGGER_RELEASED
        pressed = self._no_buttons
        if buttons:
            held = list(pressed)
            for b in buttons:
                held[b] = True
            pressed = tuple(held)
        return JoystickState(axes=tuple(axes), buttons=pressed, time=self.clock.now, connected=True)

    def neutral(self) -> JoystickState:
        """Hands off: the stick centred, nothing pressed."""
        self.last_command = HANDS_OFF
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
        if lt and keep_stick and any_nonzero(self.last_command):
            self.counts["gripper_presses"] += 1
            self.counts["active_ticks"] += 1
            return self.state(self.last_axes, lt=True)
        self.last_command = HANDS_OFF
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
        length = norm(np.array([sx, sy]))
        if length < 1e-9:
            return self.neutral()
        # The unit deflection turned by its angular error, on floats: the same operations numpy did elementwise.
        ux, uy = float(sx) / length, float(sy) / length
        c, s = math.cos(self.noise_angle), math.sin(self.noise_angle)
        ax, ay = (c * ux - s * uy) * deflection, (s * ux + c * uy) * deflection
        self.last_command = self._base_direction(ax, ay, mode)
        self.last_axes = (ax, ay)
        self.counts["active_ticks"] += 1
        return self.state(self.last_axes)

    def lapse(self) -> bool:
        """At a stop it judges due (the end of a tap, an arrival), while it pushes: whether its eyes are
        elsewhere and its hand keeps the last push on, as an overshoot (``overshoot_dir`` / ``overshoot_until``)
        for a lapse drawn from its own stream (lognormal, median ``lapse_median_s``, log-sd LAPSE_LOG_SD, at most
        LAPSE_MAX_S s). With the hand off there is no push to keep; at probability 0 nothing is drawn."""
        p = self.lapse_probability
        if p <= 0.0 or self.lapse_rng is None or not any_nonzero(self.last_command):
            return False
        rng = self.lapse_rng
        if rng.random() >= p:
            return False
        length_s = min(LAPSE_MAX_S, self.lapse_median_s * math.exp(LAPSE_LOG_SD * float(rng.standard_normal())))
        self.overshoot_dir = self.last_command.copy()
        self.overshoot_until = max(self.overshoot_until, self.clock.now + length_s)
        self.lapses += 1
        return True

    def lapse_push(self) -> JoystickState | None:
        """At an arrival where it would stop pushing: the push it keeps this tick if it lapses (``lapse``),
        else None (it stops as it judged)."""
        return self.push(self.overshoot_dir, self.mode) if self.lapse() else None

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
        return self._base_direction(float(stick[0]), float(stick[1]), mode)

    def _base_direction(self, stick_x: float, stick_y: float, mode: ControlMode) -> np.ndarray:
        lay = self.layout
        if mode is ControlMode.XY:
            v = np.array((lay.x_sign * stick_y, lay.y_sign * stick_x, 0.0))
        else:
            v = np.array((0.0, 0.0, lay.z_sign * stick_y))
        return unit(v)

    def advance_noise(self, dt: float) -> None:
        """Move the angular error on by ``dt`` seconds (AR(1), time constant NOISE_TIME_CONSTANT_S)."""
        rho = math.exp(-max(dt, 1e-3) / NOISE_TIME_CONSTANT_S)
        sd = self.noise_sd_rad
        self.noise_angle = rho * self.noise_angle + math.sqrt(1.0 - rho * rho) * sd * float(
            self.rng.standard_normal()
        )
