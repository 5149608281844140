"""The real arm's edge cases, against fakes that follow Kinova's published API: action notifications matched
to the run we started (delivered late, on another thread), the pre- and post-process aborts, ``check`` going
on after a vendor exception or an RPC time-out, the jog's servoing mode."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.hardware.test_hw_check import ENV, controller, invoke  # noqa: F401 - the controller fixture


def _arm(connection, robot):
    from study.worlds.kinova import KinovaArm

    arm = KinovaArm(connection)
    arm.connect()
    return arm


def _until(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.002)
    return predicate()


def test_the_fakes_follow_kinovas_published_enums_and_messages():
    from kortex_api.autogen.messages import Base_pb2, Common_pb2, ControlConfig_pb2, Errors_pb2

    assert Errors_pb2.ERROR_INTERNAL == 4 and not hasattr(Errors_pb2, "ERROR_TIMEOUT")
    assert [Base_pb2.ActionEvent.Name(v) for v in (6, 8, 9, 10, 11)] == [
        "ACTION_PREPROCESS_ABORT", "ACTION_POSTPROCESS_START", "ACTION_POSTPROCESS_ABORT", "ACTION_POSTPROCESS_END",
        "ACTION_FEEDBACK"]
    assert Common_pb2.ArmState.Value("ARMSTATE_BRAKE_RELEASING") == 10
    assert ControlConfig_pb2.ToolConfiguration().tool_mass_center.__class__ is ControlConfig_pb2.Position


def test_notifications_arrive_late_on_another_thread(connection, robot):
    import threading

    seen = []
    arm = _arm(connection, robot)
    arm._on_action = lambda n: seen.append(threading.current_thread().name)
    robot.subscribers.clear()
    robot.subscribers[1] = arm._on_action
    robot.notification_delay_s = 0.05
    arm.start_action("Home")
    assert seen == []  # not delivered inside the request
    assert _until(lambda: seen) and seen[0] != threading.current_thread().name
    arm.close()


def test_a_late_abort_of_a_stopped_home_does_not_end_the_next_one(connection, robot, clock):
    arm = _arm(connection, robot)
    robot.action_speed = np.radians(5.0)  # a slow Home
    robot.notification_delay_s = 0.05  # the ABORT of the stopped run arrives after the next start
    arm.start_action("Home")
    arm.stop_motion()  # ACTION_ABORT of the first run, on its way
    arm.start_action("Home")
    robot.wait_notifications()
    assert arm.action_result() is None  # the second Home still runs: the late ABORT was the first run's
    for _ in range(200):
        clock.t += 1.0
        robot.advance()
        robot.flush_notifications()
        if robot.action is None:
            break
    robot.wait_notifications()
    assert arm.action_result() == "ACTION_END"
    arm.close()


@pytest.mark.parametrize("event", ["ACTION_PREPROCESS_ABORT", "ACTION_POSTPROCESS_ABORT"])
def test_pre_and_post_process_aborts_end_the_action_as_aborted(connection, robot, event):
    arm = _arm(connection, robot)
    arm.start_action("Home")
    with robot._lock:
        identifier, _ = robot.action
        robot.action = None
        robot._notify(event, identifier, abort_details=22)
    robot.flush_notifications()
    robot.wait_notifications()
    assert arm.action_result() == "ACTION_ABORT"
    assert event in arm.action_detail and "ROBOT_IN_FAULT" in arm.action_detail
    arm.close()


def test_a_notification_for_another_action_is_ignored(connection, robot):
    arm = _arm(connection, robot)
    arm.start_action("Home")
    with robot._lock:
        robot._notify("ACTION_ABORT", 999)
    robot.flush_notifications()
    robot.wait_notifications()
    assert arm.action_result() is None
    arm.close()


def test_the_jog_sets_single_level_servoing_first(make_world, robot):
    world = make_world()
    robot.servoing_mode = 3  # left in low-level servoing by another program
    start = len(robot.calls)
    world.jog(axis=2, distance_m=0.002, speed_m_s=0.01)
    names = [n for _, n, _ in robot.calls[start:]]
    assert "SetServoingMode" in names
    assert names.index("SetServoingMode") < names.index("SendTwistCommand")
    assert robot.servoing_mode == 2


def test_check_reports_a_kserverexception_and_a_time_out_in_one_line_each_and_goes_on(robot, d435i, controller):  # noqa: F811 - the fixture
    from kortex_api.Exceptions.KServerException import KServerException

    robot.fail["GetSerialNumber"] = KServerException(4, 0, "internal error\non two lines")
    result = invoke(["--seconds", "0"], env=ENV)
    lines = result.output.strip().splitlines()[-3:]
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert lines[0].startswith("FAIL  kinova") and "KServerException" in lines[0] and "on two lines" in lines[0]
    assert lines[1].startswith("PASS  realsense") and lines[2].startswith("PASS  joystick")
    robot.fail["RefreshFeedback"] = TimeoutError("RefreshFeedback")
    result = invoke(["--seconds", "0", "--camera", "none", "--input", "none"], env=ENV)
    assert result.exit_code == 1 and "FAIL  kinova" in result.output and "RPC time-out" in result.output
