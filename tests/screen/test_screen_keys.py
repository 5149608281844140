"""The keyboard device on the participant's window's key events (a fake ``KeySource``; no window): a stick
key is held exactly from key-down to key-up, a tap moves for one tick, Shift + arrow is a fine step."""

from __future__ import annotations

import pytest

from study.inputs.keyboard import FOCUS_LOST, KeyboardDevice, KeyEvent


class FakeWindow:
    """A ``KeySource`` whose events the test queues."""

    def __init__(self) -> None:
        self.queued: list[KeyEvent] = []

    def press(self, key: str, down: bool = True, shift: bool = False) -> None:
        self.queued.append(KeyEvent(key, down, shift))

    def key_events(self) -> list[KeyEvent]:
        events, self.queued = self.queued, []
        return events


def _stick(device: KeyboardDevice, t: float = 0.0) -> tuple[float, float]:
    state = device.read(t)
    return state.axes[0], state.axes[1]


@pytest.fixture
def window():
    return FakeWindow()


def test_a_key_holds_the_stick_from_key_down_to_key_up_and_not_a_tick_longer(window):
    device = KeyboardDevice(window=window, clock=lambda: 0.0)  # the wall clock never moves: no timed hold
    device.open()
    assert device.reads_window
    window.press("up")
    assert [_stick(device) for _ in range(3)] == [(0.0, -1.0)] * 3  # SDL: up is y -1
    window.press("up", down=False)
    assert _stick(device) == (0.0, 0.0)
    window.press("left")
    window.press("down")
    assert _stick(device) == (-1.0, 1.0)  # two axes: a diagonal
    window.press("s", down=False)  # S is down too: its release ends down's hold
    assert _stick(device) == (-1.0, 0.0)
    window.press("a", down=False)
    assert _stick(device) == (0.0, 0.0)
    device.close()


def test_a_tap_between_two_ticks_moves_for_one_tick(window):
    device = KeyboardDevice(window=window)
    device.open()
    window.press("right")
    window.press("right", down=False)
    assert _stick(device) == (1.0, 0.0)
    assert _stick(device) == (0.0, 0.0)


def test_the_latest_key_on_an_axis_wins_and_the_other_takes_over_after_its_release(window):
    device = KeyboardDevice(window=window)
    device.open()
    window.press("up")
    assert _stick(device) == (0.0, -1.0)
    window.press("down")
    assert _stick(device) == (0.0, 1.0)
    window.press("down", down=False)
    assert _stick(device) == (0.0, -1.0)


def test_shift_arrow_and_ijkl_are_fine_steps_and_letters_are_buttons(window):
    device = KeyboardDevice(window=window, speed_m_s=0.05)  # a fine step: 0.2 s on the world's clock
    device.open()
    window.press("up", shift=True)
    window.press("up", down=False, shift=True)
    window.press("l")
    sticks = [_stick(device, 0.1 * k) for k in range(5)]
    assert sticks == [(0.0, -1.0), (0.0, -1.0), (1.0, 0.0), (1.0, 0.0), (0.0, 0.0)]
    window.press("b")
    pressed = device.read(1.0)
    assert pressed.buttons[1] and not device.read(1.1).buttons[1]  # B, then released for the mapper's edge
    window.press("c")
    assert device.read(1.2).axes[2] == 1.0  # the left trigger: close


def test_losing_the_keyboard_releases_every_key(window):
    device = KeyboardDevice(window=window)
    device.open()
    window.press("up")
    window.press("left")
    assert _stick(device) == (-1.0, -1.0)
    window.queued.append(KeyEvent(FOCUS_LOST, False))
    assert _stick(device) == (0.0, 0.0)


def test_a_key_held_as_the_attempt_starts_stays_held_and_earlier_presses_are_dropped(window):
    device = KeyboardDevice(window=window)
    window.press("c")  # pressed while waiting for the experimenter: not part of the attempt
    window.press("i")
    window.press("up")
    device.open()
    state = device.read(0.0)
    assert (state.axes[0], state.axes[1]) == (0.0, -1.0) and state.axes[2] == -1.0
    window.press("up", down=False)
    assert _stick(device, 0.1) == (0.0, 0.0)
