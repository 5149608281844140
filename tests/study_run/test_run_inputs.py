"""Input devices: scripted replay, keyboard through a pseudo-terminal, the pygame controller through a double."""

from __future__ import annotations

import os
import pty
import time
import types

import numpy as np
import pytest

from study.errors import UserError
from study.inputs.base import xbox_state
from study.inputs.joystick import NO_CONTROLLER, JoystickDevice
from study.inputs.keyboard import KeyboardDevice
from study.inputs.scripted import ScriptedDevice, load_script, parse_script
from vosa.joystick import ControlMode, GripperAction, JoystickMapper


def replay(device, times, mapper=None):
    mapper = mapper or JoystickMapper()
    return [mapper.map(device.read(t)) for t in times]


def test_text_and_jsonl_scripts_parse_to_the_same_events(tmp_path):
    text = (
        "time_s,action\n0.5, stick=(0,-1)  # up\n1.0 press=B\n1.5, release\n2, close\n2.5, open\n3, home\n"
        "4, unplug\n"
    )
    jsonl = "\n".join(
        [
            '{"time_s": 0.5, "stick": [0, -1]}',
            '{"time_s": 1.0, "press": "B"}',
            '{"time_s": 1.5, "action": "release"}',
            '{"time_s": 2, "action": "close"}',
            '{"time_s": 2.5, "action": "open"}',
            '{"time_s": 3, "action": "home"}',
            '{"time_s": 4, "action": "unplug"}',
        ]
    )
    (tmp_path / "a.csv").write_text(text)
    (tmp_path / "a.jsonl").write_text(jsonl)
    a, b = load_script(tmp_path / "a.csv"), load_script(tmp_path / "a.jsonl")
    assert a == b
    assert [e.kind for e in a] == ["stick", "press", "stick", "press", "press", "press", "unplug"]


def test_scripted_replay_drives_the_real_mapper():
    events = parse_script("0.2, stick=(0,-1)\n0.4, press=B\n0.6, stick=(0,1)\n0.8, close\n1.0, open\n1.2, home\n")
    device = ScriptedDevice(events)
    device.open()
    times = [round(0.1 * k, 1) for k in range(15)]
    cmds = replay(device, times)
    # before 0.2: nothing; 0.2-0.3: up = +x in the x-y mode
    assert np.allclose(cmds[0].direction, 0) and np.allclose(cmds[2].direction, [1, 0, 0])
    assert cmds[4].mode_switched and cmds[4].mode is ControlMode.Z
    # 0.4-0.5 in the z mode: up = +z; 0.6 on: down = -z
    assert np.allclose(cmds[4].direction, [0, 0, 1]) and np.allclose(cmds[6].direction, [0, 0, -1])
    assert cmds[8].gripper is GripperAction.CLOSE and cmds[10].gripper is GripperAction.OPEN
    assert cmds[12].home
    assert sum(c.mode_switched for c in cmds) == 1
    assert sum(c.gripper is not GripperAction.NONE for c in cmds) == 2


def test_two_presses_in_one_tick_both_reach_the_mapper():
    device = ScriptedDevice(parse_script("0.10, press=B\n0.12, press=B\n"))
    device.open()
    cmds = replay(device, [0.0, 0.1, 0.2, 0.3, 0.4])
    assert sum(c.mode_switched for c in cmds) == 2
    assert cmds[-1].mode is ControlMode.XY


def test_unplug_and_reopen_restarts_the_replay():
    device = ScriptedDevice(parse_script("0.5, unplug\n"))
    device.open()
    assert device.read(0.4).connected and not device.read(0.5).connected and not device.read(0.6).connected
    device.open()
    assert device.read(0.1).connected


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("1.0", "expected '<time_s>, <action>'"),
        ("x, close", "expected a time in seconds"),
        ("-1, close", "expected a time >= 0"),
        ("1, stick=(0,2)", "expected values in [-1, 1]"),
        ("1, stick=(0)", "expected 2 numbers"),
        ("1, press=Q", "expected press=A, B, X or Y"),
        ("1, jump", "expected '<time_s>, <action>'"),
        ("2, close\n1, open", "times that do not decrease"),
    ],
)
def test_bad_script_lines_are_one_clear_error(text, fragment):
    with pytest.raises(UserError) as info:
        parse_script(text, "demo.csv")
    message = str(info.value)
    assert fragment in message and message.startswith("demo.csv:") and "\n" not in message


def test_missing_script_file(tmp_path):
    with pytest.raises(UserError, match="script file not found"):
        ScriptedDevice.from_file(tmp_path / "none.csv")


def test_keyboard_through_a_pseudo_terminal():
    master, slave = pty.openpty()
    wall = [0.0]
    device = KeyboardDevice(slave, hold_s=0.5, clock=lambda: wall[0])
    try:
        with device:
            mapper = JoystickMapper()
            assert np.allclose(mapper.map(device.read()).direction, 0)
            os.write(master, b"\x1b[A")  # arrow up
            assert np.allclose(mapper.map(device.read()).direction, [1, 0, 0])
            wall[0] = 0.4
            assert np.allclose(mapper.map(device.read()).direction, [1, 0, 0])  # still held
            wall[0] = 0.6
            assert np.allclose(mapper.map(device.read()).direction, 0)  # decayed: no key-up in a terminal
            os.write(master, b"a")  # left = +y
            assert np.allclose(mapper.map(device.read()).direction, [0, 1, 0])
            os.write(master, b"bco")
            cmds = [mapper.map(device.read()) for _ in range(6)]
            assert sum(c.mode_switched for c in cmds) == 1
            assert [c.gripper for c in cmds if c.gripper is not GripperAction.NONE] == [
                GripperAction.CLOSE,
                GripperAction.OPEN,
            ]
            os.write(master, b"h")
            assert any(mapper.map(device.read()).home for _ in range(2))
    finally:
        os.close(master)
        os.close(slave)


def test_keyboard_refuses_a_pipe():
    r, w = os.pipe()
    try:
        with pytest.raises(UserError, match="needs a terminal"):
            KeyboardDevice(r).open()
    finally:
        os.close(r)
        os.close(w)


class FakeJoystick:
    def __init__(self):
        self.axes = [0.0, -1.0, -1.0, 0.0, 0.0, -1.0]
        self.buttons = [0] * 11
        self.alive = True

    def init(self):
        pass

    def quit(self):
        self.alive = False

    def get_init(self):
        return self.alive

    def get_instance_id(self):
        return 7

    def get_name(self):
        return "Xbox 360 Controller"

    def get_numaxes(self):
        return 6

    def get_numbuttons(self):
        return 11

    def get_axis(self, i):
        return self.axes[i]

    def get_button(self, i):
        return self.buttons[i]


def fake_pygame(count=1):
    joystick = FakeJoystick()
    queue = []
    pg = types.SimpleNamespace(
        JOYDEVICEREMOVED=1542,
        display=types.SimpleNamespace(init=lambda: None),
        joystick=types.SimpleNamespace(
            init=lambda: None, get_init=lambda: True, get_count=lambda: count, Joystick=lambda i: joystick
        ),
        event=types.SimpleNamespace(get=lambda: [queue.pop(0) for _ in range(len(queue))]),
    )
    return pg, joystick, queue


def test_joystick_reads_axes_and_detects_hot_unplug():
    pg, joystick, queue = fake_pygame()
    device = JoystickDevice(pygame_module=pg)
    with device:
        state = device.read(1.5)
        assert state.connected and state.axes[1] == -1.0 and state.time == 1.5
        assert np.allclose(JoystickMapper().map(state).direction, [1, 0, 0])
        joystick.buttons[1] = 1
        assert device.read().buttons[1]
        queue.append(types.SimpleNamespace(type=1542, instance_id=3))  # another controller: ignored
        assert device.read().connected
        queue.append(types.SimpleNamespace(type=1542, instance_id=7))
        assert not device.read().connected
        assert not device.read().connected


def test_no_controller_is_one_clear_line():
    pg, _, _ = fake_pygame(count=0)
    with pytest.raises(UserError) as info:
        JoystickDevice(pygame_module=pg).open()
    assert str(info.value) == NO_CONTROLLER
    # run --world kinova refuses the keyboard: the advice names the simulation only.
    assert "in the simulation, --world sim, --input keyboard" in NO_CONTROLLER


def test_real_pygame_without_a_controller(monkeypatch):
    # This machine has no controller: the real SDL path must say so in one line, headless.
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_JOYSTICK_DEVICE", "/dev/null")
    with pytest.raises(UserError, match="no game controller found"):
        JoystickDevice().open()


def test_xbox_state_layout():
    s = xbox_state((0.5, -1.0), left_trigger=True, pressed={"Y"}, time=2.0)
    assert s.axes[0] == 0.5 and s.axes[1] == -1.0 and s.axes[2] == 1.0 and s.axes[5] == -1.0
    assert s.buttons[3] and not s.buttons[1] and s.time == 2.0


def _pending(fd: int) -> bytes:
    import select

    data = b""
    while select.select([fd], [], [], 0.05)[0]:
        data += os.read(fd, 1024)
    return data


def test_fine_keys_are_one_centimetre_steps_on_the_worlds_clock():
    master, slave = pty.openpty()
    device = KeyboardDevice(slave, speed_m_s=0.05, clock=lambda: 0.0)
    try:
        with device:
            mapper = JoystickMapper()
            os.write(master, b"i")  # up = +x
            dirs = [mapper.map(device.read(t)).direction for t in (0.0, 0.1, 0.2, 0.3)]
            # 0.2 s of full stick at 5 cm/s: two 10 Hz ticks, 1 cm.
            assert np.allclose(dirs[0], [1, 0, 0]) and np.allclose(dirs[1], [1, 0, 0])
            assert np.allclose(dirs[2], 0) and np.allclose(dirs[3], 0)
            os.write(master, b"\x1b[1;2Dj")  # Shift+left, then j: two steps to the left (+y), one after the other
            dirs = [mapper.map(device.read(t)).direction for t in np.arange(1.0, 1.6, 1 / 30)]
            moving = [d for d in dirs if np.linalg.norm(d) > 0]
            assert len(moving) == 12 and all(np.allclose(d, [0, 1, 0]) for d in moving)  # 0.4 s at 30 Hz
    finally:
        os.close(master)
        os.close(slave)


def test_a_fine_step_moves_the_simulated_arm_one_centimetre():
    from study.scenes import load_scene, scene_path
    from study.trial import run_attempt
    from study.worlds.pybullet_world import PyBulletWorld
    from vosa.assistance import make_policy

    master, slave = pty.openpty()
    rows = []
    device = KeyboardDevice(slave, speed_m_s=0.05)
    try:
        with PyBulletWorld() as world, device:
            os.write(master, b"l")  # right = -y
            run_attempt(world, device, make_policy("teleop"), load_scene(scene_path("pick_and_place")),
                        control_rate_hz=10.0, perception_rate_hz=2.0, time_limit_s=1.5, on_sample=rows.append,
                        on_intents=lambda t, s: None)  # fmt: skip
    finally:
        os.close(master)
        os.close(slave)
    start, end = np.array(rows[0]["ee_position"]), np.array(rows[-1]["ee_position"])
    assert end[1] - start[1] == pytest.approx(-0.010, abs=0.0015)
    assert abs(end[0] - start[0]) < 0.002 and abs(end[2] - start[2]) < 0.002


def test_the_key_legend_is_shown_when_the_device_opens():
    import io

    master, slave = pty.openpty()
    out = io.StringIO()
    try:
        with KeyboardDevice(slave, legend_to=out):
            pass
    finally:
        os.close(master)
        os.close(slave)
    assert "1 cm step" in out.getvalue() and "mode" in out.getvalue() and out.getvalue().count("\n") == 1


def test_keys_left_at_the_end_of_an_attempt_are_discarded():
    master, slave = pty.openpty()
    try:
        device = KeyboardDevice(slave)
        device.open()
        os.write(master, b"\x1b[A" * 40)  # a held arrow's repeats that the loop never read
        time.sleep(0.05)
        device.close()
        assert _pending(slave) == b""
        os.write(master, b"5\n")
        assert _pending(slave) == b"5\n"  # what is typed after the attempt is read as usual
    finally:
        os.close(master)
        os.close(slave)


def test_every_prompt_discards_keys_typed_ahead_on_a_terminal():
    import io
    import threading

    from study.survey import TerminalIO

    master, slave = pty.openpty()
    stdin = os.fdopen(slave, "r", closefd=False)
    answers = []
    try:
        shown = io.StringIO()
        terminal = TerminalIO(stdin, shown)
        os.write(master, b"\x1b[A\x1b[A7\n")  # typed before the prompt: an arrow's repeats and a stray answer
        time.sleep(0.05)
        asking = threading.Thread(target=lambda: answers.append(terminal.ask("your answer: ")), daemon=True)
        asking.start()
        deadline = time.monotonic() + 5
        while "your answer" not in shown.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)  # the prompt shows once the keys typed ahead are gone
        os.write(master, b"5\n")
        asking.join(5)
    finally:
        stdin.close()
        os.close(master)
        os.close(slave)
    assert answers == ["5"]


def test_a_pipes_lines_are_never_discarded():
    import io

    from study.survey import TerminalIO

    r, w = os.pipe()
    os.write(w, b"6\n2\n")
    os.close(w)
    with os.fdopen(r) as stdin:
        terminal = TerminalIO(stdin, io.StringIO())
        assert terminal.ask("a: ") == "6" and terminal.ask("b: ") == "2"
