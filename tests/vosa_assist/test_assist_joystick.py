"""Design 1.7: the Xbox 360 mapping (modes, B edge, dead zone, normalisation, triggers, Y)."""

from __future__ import annotations

import numpy as np
import pytest

from vosa.joystick import (
    XBOX360_LAYOUT,
    ControlMode,
    DeadZone,
    GripperAction,
    JoystickLayout,
    JoystickMapper,
    JoystickState,
    map_joystick,
    stick_direction,
)

B, Y = 1, 3


def pad(
    x: float = 0.0, y: float = 0.0, lt: float = -1.0, rt: float = -1.0, buttons: tuple[int, ...] = ()
) -> JoystickState:
    """An SDL Xbox 360 state: stick (x right +, y down +), triggers -1 released .. +1 pressed."""
    pressed = tuple(i in buttons for i in range(11))
    return JoystickState(axes=(x, y, lt, 0.0, 0.0, rt), buttons=pressed)


def test_default_layout_is_sdls_xbox_360() -> None:
    L = XBOX360_LAYOUT
    assert (L.axis_stick_x, L.axis_stick_y, L.axis_left_trigger, L.axis_right_trigger) == (0, 1, 2, 5)
    assert (L.button_a, L.button_b, L.button_x, L.button_y) == (0, 1, 2, 3)
    assert L.dead_zone == 0.05 and L.normalise and L.trigger_threshold == 0.9


def test_rest_gives_no_command() -> None:
    cmd = map_joystick(pad(), None, ControlMode.XY)
    assert cmd.magnitude == 0.0 and cmd.gripper is GripperAction.NONE and not cmd.home and not cmd.mode_switched


@pytest.mark.parametrize(
    ("stick", "expected"),
    [((0.0, -1.0), (1, 0, 0)), ((0.0, 1.0), (-1, 0, 0)), ((-1.0, 0.0), (0, 1, 0)), ((1.0, 0.0), (0, -1, 0))],
)
def test_xy_mode_up_is_forward_and_left_is_left(stick: tuple[float, float], expected: tuple[int, int, int]) -> None:
    cmd = map_joystick(pad(*stick), None, ControlMode.XY)
    np.testing.assert_allclose(cmd.direction, expected)


def test_z_mode_up_is_up_and_left_right_is_ignored() -> None:
    np.testing.assert_allclose(map_joystick(pad(0.0, -0.5), None, ControlMode.Z).direction, [0, 0, 1])
    np.testing.assert_allclose(map_joystick(pad(0.3, 0.8), None, ControlMode.Z).direction, [0, 0, -1])
    assert map_joystick(pad(1.0, 0.0), None, ControlMode.Z).magnitude == 0.0


def test_signs_are_a_layout_option() -> None:
    facing = JoystickLayout(x_sign=1.0, y_sign=1.0)
    np.testing.assert_allclose(stick_direction(pad(0.0, -1.0), ControlMode.XY, facing), [-1, 0, 0])
    np.testing.assert_allclose(stick_direction(pad(-1.0, 0.0), ControlMode.XY, facing), [0, -1, 0])
    with pytest.raises(ValueError, match="x_sign must be"):
        JoystickLayout(x_sign=0.5)


def test_b_toggles_the_mode_on_its_press_edge_only() -> None:
    m = JoystickMapper()
    assert m.map(pad()).mode is ControlMode.XY
    c = m.map(pad(buttons=(B,)))
    assert c.mode is ControlMode.Z and c.mode_switched
    # Held: no further toggles.
    for _ in range(3):
        c = m.map(pad(0.0, -1.0, buttons=(B,)))
        assert c.mode is ControlMode.Z and not c.mode_switched
    np.testing.assert_allclose(c.direction, [0, 0, 1])
    m.map(pad())
    c = m.map(pad(0.0, -1.0, buttons=(B,)))
    assert c.mode is ControlMode.XY and c.mode_switched
    np.testing.assert_allclose(c.direction, [1, 0, 0])  # read in the new mode
    m.reset()
    assert m.mode is ControlMode.XY


def test_per_axis_dead_zone_and_normalisation() -> None:
    assert map_joystick(pad(0.04, -0.049), None, ControlMode.XY).magnitude == 0.0
    c = map_joystick(pad(0.04, -0.06), None, ControlMode.XY)  # x under the dead zone is dropped
    np.testing.assert_allclose(c.direction, [1, 0, 0])
    c = map_joystick(pad(-0.3, -0.3), None, ControlMode.XY)
    np.testing.assert_allclose(c.direction, np.array([1, 1, 0]) / np.sqrt(2))


def test_radial_dead_zone() -> None:
    radial = JoystickLayout(dead_zone_mode=DeadZone.RADIAL)
    assert not stick_direction(pad(0.03, 0.03), ControlMode.XY, radial).any()  # norm 0.042 < 0.05
    # Each axis is under the dead zone, but the vector is not: radially it counts.
    direction = stick_direction(pad(0.04, -0.04), ControlMode.XY, radial)
    np.testing.assert_allclose(direction, [0.7071, -0.7071, 0], atol=1e-4)


def test_dead_zone_mode_from_text() -> None:
    assert JoystickLayout(dead_zone_mode="radial").dead_zone_mode is DeadZone.RADIAL  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dead_zone_mode must be 'axis' or 'radial', got 'round'"):
        JoystickLayout(dead_zone_mode="round")  # type: ignore[arg-type]


def test_normalisation_off_keeps_the_deflection_capped_at_one() -> None:
    raw = JoystickLayout(normalise=False)
    np.testing.assert_allclose(stick_direction(pad(0.0, -0.5), ControlMode.XY, raw), [0.5, 0, 0])
    corner = stick_direction(pad(1.0, -1.0), ControlMode.XY, raw)
    assert np.linalg.norm(corner) == pytest.approx(1.0)


def test_z_gain_matters_only_without_normalisation() -> None:
    amplified = JoystickLayout(normalise=False, z_gain_open=3.0, z_gain_closed=15.0)
    np.testing.assert_allclose(stick_direction(pad(0.0, -0.2), ControlMode.Z, amplified), [0, 0, 0.6])
    closed = stick_direction(pad(0.0, -0.2), ControlMode.Z, amplified, gripper_closed=True)
    np.testing.assert_allclose(closed, [0, 0, 1])  # 0.2 x 15 = 3, capped at 1
    normed = JoystickLayout(z_gain_open=3.0)
    np.testing.assert_allclose(stick_direction(pad(0.0, -0.2), ControlMode.Z, normed), [0, 0, 1])


def test_triggers_close_and_open_on_their_press_edge_when_fully_pressed() -> None:
    m = JoystickMapper()
    m.map(pad())
    assert m.map(pad(lt=0.7)).gripper is GripperAction.NONE  # 0.85 of the travel: not fully pressed
    assert m.map(pad(lt=0.9)).gripper is GripperAction.CLOSE  # 0.95
    assert m.map(pad(lt=1.0)).gripper is GripperAction.NONE  # still held
    m.map(pad())
    assert m.map(pad(rt=1.0)).gripper is GripperAction.OPEN
    m.map(pad())
    assert m.map(pad(lt=1.0, rt=1.0)).gripper is GripperAction.NONE  # both at once cancel out


def test_held_inputs_at_start_do_not_fire() -> None:
    c = map_joystick(pad(lt=1.0, buttons=(B, Y)), None, ControlMode.XY)
    assert c.gripper is GripperAction.NONE and not c.home and not c.mode_switched and c.mode is ControlMode.XY


def test_y_requests_home_on_its_press_edge() -> None:
    m = JoystickMapper()
    m.map(pad())
    assert m.map(pad(buttons=(Y,))).home
    assert not m.map(pad(buttons=(Y,))).home


def test_disconnect_gives_a_zero_command_and_forgets_held_buttons() -> None:
    m = JoystickMapper()
    m.map(pad(buttons=(B,)))
    c = m.map(JoystickState(connected=False, axes=(0.0, -1.0, 1.0, 0, 0, -1), buttons=(True,) * 11))
    assert c.magnitude == 0.0 and c.gripper is GripperAction.NONE and not c.home and c.mode is ControlMode.XY
    c = m.map(pad(lt=1.0, buttons=(B,)))  # reconnect with things held: no edges
    assert c.gripper is GripperAction.NONE and not c.mode_switched


def test_a_state_with_too_few_axes_is_refused() -> None:
    with pytest.raises(ValueError, match="needs at least 6 axes and 4 buttons"):
        map_joystick(JoystickState(axes=(0.0, 0.0), buttons=(False,) * 4), None, ControlMode.XY)
