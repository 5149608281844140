"""``vosa-study check`` against the fake arm, camera and controller."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from study.errors import UserError

ENV = {"VOSA_KINOVA_IP": "10.0.0.7", "VOSA_KINOVA_USERNAME": "lab", "VOSA_KINOVA_PASSWORD": "s3cret"}


@pytest.fixture
def controller(monkeypatch):
    import fake_pygame

    from study.commands import check
    from study.inputs.joystick import JoystickDevice

    pg = fake_pygame.FakePygame()
    monkeypatch.setattr(check, "JOYSTICK_FACTORY", lambda index: JoystickDevice(index, pygame_module=pg))
    return pg


def invoke(args, env=ENV, input=None):
    from study.cli import app

    return CliRunner().invoke(app, ["check", *args], env=env, input=input)


def moving_twists(robot):
    return [p for _, n, p in robot.calls if n == "SendTwistCommand" and any(p["twist"].values())]


def test_check_passes_every_device_and_moves_nothing(robot, d435i, controller):
    result = invoke(["--world", "kinova", "--camera", "realsense", "--input", "joystick", "--seconds", "0"])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "serial FAKE-GEN3-0001, firmware 2.5.2" in out
    assert "kinova: tool pose x" in out and "kinova: joints" in out
    assert "realsense: colour intrinsics 640x480 fx 615.3" in out and "depth scale 1.000 mm/unit" in out
    assert "valid depth 100 %" in out
    assert "joystick: controller 'Xbox 360 Controller'" in out and "axes +0.00 -0.50 -1.00" in out
    summary = out.strip().splitlines()[-3:]
    assert [line.split()[:2] for line in summary] == [["PASS", "kinova"], ["PASS", "realsense"], ["PASS", "joystick"]]
    assert moving_twists(robot) == []
    assert "ExecuteActionFromReference" not in robot.names() and "SendGripperCommand" not in robot.names()
    assert robot.names()[-4:] == ["Stop", "Unsubscribe", "CloseSession", "TCPTransport.disconnect"]


def test_check_reports_each_failure_and_exits_1(robot, controller):
    controller.count = 0  # no controller plugged in; no camera registered either
    result = invoke(["--seconds", "0", "--kinova-password", "wrong"])
    assert result.exit_code == 1, result.output
    lines = result.output.strip().splitlines()[-3:]
    assert lines[0].startswith("FAIL  kinova") and "refused the session" in lines[0]
    assert lines[1].startswith("FAIL  realsense") and "no RealSense camera found" in lines[1]
    assert lines[2].startswith("FAIL  joystick") and "no game controller found" in lines[2]


def test_check_with_a_missing_vendor_module_names_the_install_step(monkeypatch, d435i):
    monkeypatch.setitem(sys.modules, "kortex_api", None)
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    result = invoke(["--input", "none", "--seconds", "0"])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()[-2:]
    assert lines[0].startswith("FAIL  kinova") and "kortex_api is not installed" in lines[0]
    assert "pip install" in lines[0]
    assert lines[1].startswith("FAIL  realsense") and "pyrealsense2 is not installed" in lines[1]


def test_check_without_an_address_says_where_to_put_it(d435i):
    result = invoke(["--camera", "none", "--input", "none"], env={"VOSA_KINOVA_IP": ""})
    assert result.exit_code == 1
    assert "pass --kinova-ip or set VOSA_KINOVA_IP" in result.output


def test_bad_options_are_user_errors():
    result = invoke(["--world", "pybullet"])
    assert isinstance(result.exception, UserError)
    assert str(result.exception) == "--world: expected one of kinova, none, got 'pybullet'"
    result = invoke(["--world", "none", "--camera", "none", "--input", "none"])
    assert isinstance(result.exception, UserError) and "nothing to check" in str(result.exception)


def test_move_asks_first_and_a_no_moves_nothing(robot):
    result = invoke(["--camera", "none", "--input", "none", "--move"], input="n\n")
    assert result.exit_code == 0, result.output
    assert "Jog the tool 2 cm up and back at 1 cm/s?" in result.output and "jog skipped" in result.output
    assert moving_twists(robot) == []


def test_sensing_pose_asks_first_and_a_no_moves_nothing(robot):
    result = invoke(["--camera", "none", "--input", "none", "--sensing-pose"], input="n\n")
    assert result.exit_code == 0, result.output
    assert "Move the arm to the sensing pose" in result.output and "sensing pose skipped" in result.output
    assert "from the authors' sensing pose" in result.output
    assert "ExecuteAction" not in robot.names() and moving_twists(robot) == []


def test_move_jogs_two_centimetres_up_and_back_at_low_speed(robot, clock):
    from study.commands.check import check_kinova

    lines: list[str] = []
    start = robot.tool_pose()[:3, 3].copy()
    result = check_kinova({"kinova_ip": "10.0.0.7", "kinova_username": "lab", "kinova_password": "s3cret"},
                          move=True, confirm=lambda question: True, echo=lines.append, clock=clock, sleep=clock.sleep)
    assert result.ok, result.detail
    sent = moving_twists(robot)
    assert {round(t["twist"]["linear_z"], 6) for t in sent} == {0.01, -0.01}  # 1 cm/s, up then down
    assert all(t["twist"]["linear_x"] == t["twist"]["linear_y"] == 0.0 for t in sent)
    assert all(t["reference_frame"] == 3 for t in sent)
    peak_mm = float(re.search(r"jog ([0-9.]+) mm and back", result.detail).group(1))
    assert peak_mm == pytest.approx(20.0, abs=0.5)
    np.testing.assert_allclose(robot.tool_pose()[:3, 3], start, atol=1e-3)
    assert robot.linear.tolist() == [0.0, 0.0, 0.0]


def test_a_controller_unplugged_during_the_check_fails_it(controller):
    from study.commands.check import check_joystick
    from study.inputs.joystick import JoystickDevice

    t = [0.0]

    def clock():
        return t[0]

    def sleep(dt):
        t[0] += dt
        if t[0] > 0.5:
            controller.unplug()

    result = check_joystick(JoystickDevice(0, pygame_module=controller), seconds=2.0, echo=lambda s: None,
                            clock=clock, sleep=sleep)
    assert not result.ok and "disconnected" in result.detail
