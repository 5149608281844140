"""What the operator keeps within a tick (its velocity judgement, the stick's state template, the shared constants)
gives what computing it afresh gives, and goes stale on no new snapshot."""

from __future__ import annotations

import numpy as np
import pytest

from study.inputs.base import N_AXES, N_BUTTONS, TRIGGER_PRESSED, TRIGGER_RELEASED
from study.simulated.stick import HANDS_OFF, Stick, mode_axes
from study.simulated.view import VELOCITY_WINDOW_S, Clock, DelayedView, Snapshot
from vosa.joystick import XBOX360_LAYOUT, ControlMode, JoystickLayout


def _snap(t: float, x: float) -> Snapshot:
    return Snapshot(t, np.array([x, 0.0, 0.2]), False, False, {}, np.zeros(3))


def _view(times: list[float], xs: list[float]) -> DelayedView:
    view = DelayedView(0.3)
    for t, x in zip(times, xs, strict=True):
        view.add(_snap(t, x))
    return view


def test_velocity_is_judged_afresh_for_a_new_snapshot_and_the_same_tick_shown_again() -> None:
    view = _view([0.0, 0.1, 0.2, 0.3], [0.50, 0.51, 0.52, 0.53])
    newest = view.history[-1]
    np.testing.assert_allclose(view.velocity(newest), [0.1, 0.0, 0.0])
    assert view.velocity(newest) is view.velocity(newest)  # judged once for the snapshot
    # The same tick shown again with the arm elsewhere: the newer view counts, and so does its velocity.
    again = _snap(0.3, 0.55)
    view.add(again)
    np.testing.assert_allclose(view.velocity(again), [(0.55 - 0.51) / VELOCITY_WINDOW_S, 0.0, 0.0])
    assert view.window_start(again) is view.before(0.3 - VELOCITY_WINDOW_S)
    # A reset (the clock goes back): nothing before the first snapshot, no velocity.
    first = _snap(0.0, 0.4)
    view.add(first)
    assert view.window_start(first) is None
    np.testing.assert_array_equal(view.velocity(first), np.zeros(3))


def test_the_shared_arrays_cannot_be_written() -> None:
    view = _view([0.0, 0.2], [0.5, 0.52])
    shared = [view.velocity(view.history[-1]), HANDS_OFF, mode_axes(ControlMode.XY), mode_axes(ControlMode.Z)]
    for array in shared:
        with pytest.raises(ValueError):
            array[0] = 1.0


@pytest.mark.parametrize("layout", [XBOX360_LAYOUT, JoystickLayout(axis_stick_x=3, axis_stick_y=4, button_b=9)])
def test_the_stick_state_is_the_controller_state_built_in_full(layout: JoystickLayout) -> None:
    clock = Clock(now=1.25)
    stick = Stick(layout, clock, {}, np.random.default_rng(0), 0.0)
    cases = [((0.0, 0.0), False, False, ()), ((1.7, -0.4), True, False, ()), ((-2.0, 0.9), False, True, (1, 3)),
             ((0.3, 0.3), True, True, (layout.button_b,))]
    for (sx, sy), lt, rt, buttons in cases:
        axes = [0.0] * max(N_AXES, layout.min_axes)
        axes[layout.axis_stick_x] = float(np.clip(sx, -1.0, 1.0))
        axes[layout.axis_stick_y] = float(np.clip(sy, -1.0, 1.0))
        axes[layout.axis_left_trigger] = TRIGGER_PRESSED if lt else TRIGGER_RELEASED
        axes[layout.axis_right_trigger] = TRIGGER_PRESSED if rt else TRIGGER_RELEASED
        pressed = [False] * max(N_BUTTONS, layout.min_buttons)
        for b in buttons:
            pressed[b] = True
        state = stick.state((sx, sy), lt=lt, rt=rt, buttons=buttons)
        assert state.axes == tuple(axes)
        assert state.buttons == tuple(pressed)
        assert state.time == 1.25 and state.connected
    assert stick.state().buttons == stick.state().buttons and not any(stick.state().buttons)
