"""The Kinova Gen3 world against the fake Kortex API: connection, twists, gripper, sensing pose, exits, watchdog."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from study.errors import UserError
from study.protocol import load_protocol
from study.worlds.base import TaskState, WorldCommand, WorldInterrupted
from study.worlds.kinova import KinovaConfig, KinovaConnection, KinovaWorld, make_kinova_world
from study.worlds.kinova_motion import AUTHORS_SENSING_JOINTS_DEG
from vosa.joystick import GripperAction

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"

HOME_DEG = (0.0, 15.0, 180.0, 230.0, 0.0, 55.0, 90.0)


def twists(robot):
    return [p for _, name, p in robot.calls if name == "SendTwistCommand"]


def tail(robot, n):
    return robot.names()[-n:]


def test_connect_opens_a_session_with_the_given_credentials(make_world, robot):
    world = make_world()
    create = next(p for _, name, p in robot.calls if name == "CreateSession")
    assert create["username"] == "lab"
    assert "password" not in create  # the fake never logs it; the session was still authenticated
    assert create["session_inactivity_timeout"] == 60_000
    assert create["connection_inactivity_timeout"] == 2_000
    assert robot.sessions_open == 1
    assert world.info["serial"] == "FAKE-GEN3-0001"
    assert world.info["firmware"].startswith("2.5.2")
    assert "OnNotificationActionTopic" in robot.names()
    # Connecting moves nothing.
    assert not any(np.any([t["twist"][k] for k in t["twist"]]) for t in twists(robot))
    assert "ExecuteActionFromReference" not in robot.names()


def test_credentials_come_from_options_or_the_environment_never_defaults():
    env = {"VOSA_KINOVA_IP": "10.1.1.1", "VOSA_KINOVA_USERNAME": "u", "VOSA_KINOVA_PASSWORD": "p"}
    c = KinovaConnection.from_options(environ=env)
    assert (c.ip, c.username, c.password, c.port) == ("10.1.1.1", "u", "p", 10000)
    c = KinovaConnection.from_options(ip="10.2.2.2", username="v", password="q", environ=env)
    assert (c.ip, c.username, c.password) == ("10.2.2.2", "v", "q")
    assert "q" not in repr(c)
    with pytest.raises(UserError) as err:
        KinovaConnection.from_options(environ={})
    assert "--kinova-ip" in str(err.value) and "VOSA_KINOVA_IP" in str(err.value)
    with pytest.raises(UserError, match="VOSA_KINOVA_PASSWORD"):
        KinovaConnection.from_options(environ={"VOSA_KINOVA_IP": "x", "VOSA_KINOVA_USERNAME": "u"})


def test_unreachable_arm_and_wrong_password_are_one_line_errors(clock, robot):
    with pytest.raises(UserError, match=r"cannot reach the Kinova Gen3 at 10\.9\.9\.9:10000") as err:
        KinovaWorld(KinovaConnection("10.9.9.9", "lab", "s3cret"), clock=clock, sleep=clock.sleep)
    assert "\n" not in str(err.value)
    with pytest.raises(UserError, match="refused the session") as err:
        KinovaWorld(KinovaConnection("10.0.0.7", "lab", "wrong"), clock=clock, sleep=clock.sleep)
    assert "\n" not in str(err.value)
    assert robot.names()[-1] == "TCPTransport.disconnect"  # nothing left open
    assert robot.sessions_open == 0


def test_missing_kortex_api_gives_a_one_line_install_hint(monkeypatch, clock, connection):
    monkeypatch.setitem(sys.modules, "kortex_api", None)  # what an uninstalled package looks like to import
    with pytest.raises(UserError) as err:
        KinovaWorld(connection, clock=clock, sleep=clock.sleep)
    message = str(err.value)
    assert message.startswith("kortex_api is not installed")
    assert "pip install" in message and "docs/hardware.md" in message and "\n" not in message


def test_reset_readies_the_arm_opens_the_gripper_and_moves_to_the_sensing_pose(make_world, robot):
    world = make_world()
    obs = world.reset(scene=None)
    names = robot.names()
    i_servo, i_grip, i_exec = (names.index(n) for n in ("SetServoingMode", "SendGripperCommand", "ExecuteAction"))
    assert i_servo < i_exec and i_grip < i_exec
    servo = next(p for _, n, p in robot.calls if n == "SetServoingMode")
    assert servo["servoing_mode"] == 2  # SINGLE_LEVEL_SERVOING
    grip = next(p for _, n, p in robot.calls if n == "SendGripperCommand")
    assert grip["mode"] == 3 and grip["gripper"]["finger"][0]["value"] == 0.0  # GRIPPER_POSITION, open
    executed = next(p for _, n, p in robot.calls if n == "ExecuteAction")
    sent = [a["value"] for a in executed["reach_joint_angles"]["joint_angles"]["joint_angles"]]
    np.testing.assert_allclose(sent, AUTHORS_SENSING_JOINTS_DEG)  # no scene: the authors' angles
    np.testing.assert_allclose(np.degrees(robot.q) % 360, AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)
    assert obs.time == 0.0 and not obs.homing and not obs.gripper_closed
    np.testing.assert_allclose(obs.ee_position, robot.tool_pose()[:3, 3], atol=1e-9)
    assert obs.ee_orientation.shape == (4,) and abs(np.linalg.norm(obs.ee_orientation) - 1) < 1e-9
    np.testing.assert_allclose(np.degrees(obs.joint_positions) % 360, AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)


def test_the_saved_action_path_stays_an_option(make_world, robot):
    world = make_world(KinovaConfig(home_action="Home"))
    world.reset(scene=None)
    executed = next(p for _, n, p in robot.calls if n == "ExecuteActionFromReference")
    assert executed["identifier"] == 1  # "Home" in the arm's action list
    assert "ExecuteAction" not in robot.names()
    np.testing.assert_allclose(np.degrees(robot.q) % 360, np.array(HOME_DEG) % 360, atol=1e-6)


def test_reset_clears_a_fault_before_homing(make_world, robot):
    world = make_world()
    robot.inject_fault()
    world.reset(scene=None)
    names = robot.names()
    assert names.index("ClearFaults") < names.index("ExecuteAction")
    assert any("fault cleared" in text for _, text in world.events)


def test_a_fault_during_the_move_at_reset_interrupts_in_one_line_and_the_arm_is_stopped(make_world, robot):
    world = make_world()
    original = robot.start_joint_move

    def start_then_fault(identifier, target):
        original(identifier, target)
        robot.inject_fault()  # an obstacle: the arm aborts the move and faults

    robot.start_joint_move = start_then_fault
    with pytest.raises(WorldInterrupted, match="the arm is in fault") as err:
        world.reset(scene=None)
    assert "\n" not in str(err.value) and "vosa-study run" in str(err.value)
    assert "Stop" in tail(robot, 3)


def test_twists_are_base_frame_metres_per_second_capped_at_the_protocol_speed(make_world, robot, clock):
    world = make_world(KinovaConfig(speed_m_s=0.05))
    start = world.reset(scene=None).ee_position
    for _ in range(10):
        obs = world.step(WorldCommand(velocity=np.array([0.03, 0.0, 0.0])))
    sent = twists(robot)[-1]
    assert sent["reference_frame"] == 3  # CARTESIAN_REFERENCE_FRAME_BASE
    assert sent["duration"] == 0
    assert sent["twist"]["linear_x"] == pytest.approx(0.03)
    assert sent["twist"]["linear_y"] == sent["twist"]["linear_z"] == 0.0
    assert sent["twist"]["angular_x"] == sent["twist"]["angular_y"] == sent["twist"]["angular_z"] == 0.0
    # 10 ticks of 0.1 s at 3 cm/s: 3 cm along base x (so the units are m/s and the frame is the base's).
    np.testing.assert_allclose(obs.ee_position - start, [0.03, 0.0, 0.0], atol=1e-3)
    assert obs.time == pytest.approx(1.0)
    world.step(WorldCommand(velocity=np.array([0.3, -0.4, 0.0])))
    capped = twists(robot)[-1]["twist"]
    assert np.hypot(capped["linear_x"], capped["linear_y"]) == pytest.approx(0.05)
    assert capped["linear_x"] == pytest.approx(0.03) and capped["linear_y"] == pytest.approx(-0.04)


def test_a_non_finite_velocity_stops_the_arm_and_raises(make_world, robot):
    world = make_world()
    world.reset(scene=None)
    world.step(WorldCommand(velocity=np.array([0.01, 0.0, 0.0])))
    with pytest.raises(ValueError, match="non-finite"):
        world.step(WorldCommand(velocity=np.array([np.nan, 0.0, 0.0])))
    assert tail(robot, 2) == ["SendTwistCommand", "Stop"]
    assert twists(robot)[-1]["twist"]["linear_x"] == 0.0


def test_step_keeps_the_wall_clock_tick_and_counts_overruns(make_world, clock):
    world = make_world(KinovaConfig(control_rate_hz=10.0))
    world.reset(scene=None)
    times = [world.step(WorldCommand()).time for _ in range(3)]
    np.testing.assert_allclose(times, [0.1, 0.2, 0.3], atol=1e-9)
    assert world.overruns == 0
    clock.t += 0.35  # a slow tick (perception, a GC pause): no sleep, a fresh schedule, one overrun
    t = world.step(WorldCommand()).time
    assert world.overruns == 1 and t == pytest.approx(0.65)  # late: observed at once, not a tick later
    assert world.step(WorldCommand()).time == pytest.approx(0.75)


def test_gripper_position_commands_and_the_last_release_time(make_world, robot, clock):
    world = make_world(KinovaConfig(gripper_closed=0.8))
    world.reset(scene=None)
    obs = world.step(WorldCommand(gripper=GripperAction.CLOSE))
    assert obs.gripper_closed
    grips = [p for _, n, p in robot.calls if n == "SendGripperCommand"]
    assert grips[-1]["mode"] == 3 and grips[-1]["gripper"]["finger"][0]["value"] == pytest.approx(0.8)
    for _ in range(4):
        world.step(WorldCommand())
    assert world.last_release_time is None
    obs = world.step(WorldCommand(gripper=GripperAction.OPEN))
    assert not obs.gripper_closed
    grips = [p for _, n, p in robot.calls if n == "SendGripperCommand"]
    assert grips[-1]["gripper"]["finger"][0]["value"] == 0.0
    # Released during the 6th tick, i.e. at 0.5 s on the world clock.
    assert world.last_release_time == pytest.approx(0.5)
    world.confirm_success()
    status = world.status()
    assert status.state is TaskState.SUCCESS and "last gripper release at 0.50 s" in status.reason


def test_go_home_backs_off_then_moves_without_the_participants_twists_until_it_ends(make_world, robot):
    world = make_world()
    world.reset(scene=None)
    for _ in range(10):
        world.step(WorldCommand(velocity=np.array([0.0, 0.05, 0.0])))
    n_calls = len(robot.calls)
    obs = world.step(WorldCommand(velocity=np.array([0.0, 0.05, 0.0]), go_home=True))
    assert obs.homing
    homing_ticks = 0
    while obs.homing:
        obs = world.step(WorldCommand(velocity=np.array([0.05, 0.0, 0.0])))  # ignored while homing
        homing_ticks += 1
        assert homing_ticks < 200
    assert robot.names().count("ExecuteAction") == 2
    # Every twist sent while homing is the back-off (-x, +z) or a stop: the participant's +x never reached the arm.
    sent = [p["twist"] for _, n, p in robot.calls[n_calls:] if n == "SendTwistCommand"]
    assert all(t["linear_x"] <= 0.0 and t["linear_y"] == 0.0 for t in sent)
    backoff = [t for t in sent if t["linear_z"] > 0]
    assert len(backoff) == pytest.approx(3.0 * 10, abs=2) and backoff[0]["linear_x"] == pytest.approx(-0.03)
    # After the move started, no twist at all (one would abort it).
    i_exec = max(i for i, (_, n, _) in enumerate(robot.calls) if n == "ExecuteAction")
    assert "SendTwistCommand" not in [n for _, n, _ in robot.calls[i_exec:]][:-1]
    np.testing.assert_allclose(np.degrees(robot.q) % 360, AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)


def test_a_fault_while_moving_to_the_sensing_pose_mid_attempt_interrupts_it(make_world, robot):
    world = make_world(KinovaConfig(backoff_s=0.0))
    world.reset(scene=None)
    robot.action_speed = np.radians(2.0)  # a slow move, so the fault comes while it runs
    obs = world.step(WorldCommand(go_home=True))
    while robot.action is None:
        obs = world.step(WorldCommand())
    assert obs.homing
    robot.inject_fault()
    with pytest.raises(WorldInterrupted, match="the arm is in fault"):
        world.step(WorldCommand())
    assert any("interrupted" in text for _, text in world.events)


def test_close_sends_zero_twist_and_stop_before_the_session_closes(make_world, robot):
    world = make_world()
    world.reset(scene=None)
    world.step(WorldCommand(velocity=np.array([0.02, 0.0, 0.0])))
    world.close()
    names = robot.names()
    i_close = names.index("CloseSession")
    assert names[i_close - 3:i_close] == ["SendTwistCommand", "Stop", "Unsubscribe"]
    assert twists(robot)[-1]["twist"]["linear_x"] == 0.0
    assert robot.linear.tolist() == [0.0, 0.0, 0.0]
    world.close()  # idempotent
    assert robot.names().count("CloseSession") == 1


@pytest.mark.parametrize("exc", [RuntimeError("policy failed"), KeyboardInterrupt()])
def test_an_exception_or_ctrl_c_inside_the_world_block_stops_the_arm(make_world, robot, exc):
    world = make_world()
    with pytest.raises(type(exc)), world:
        world.reset(scene=None)
        world.step(WorldCommand(velocity=np.array([0.0, 0.0, 0.04])))
        assert robot.linear[2] == pytest.approx(0.04)
        raise exc
    names = robot.names()
    i_close = names.index("CloseSession")
    assert names[i_close - 3:i_close - 1] == ["SendTwistCommand", "Stop"]
    assert robot.linear.tolist() == [0.0, 0.0, 0.0]


def test_stop_never_raises_even_when_the_arm_rejects_it(make_world, robot):
    from kortex_api.Exceptions.KServerException import KServerException

    world = make_world()
    world.reset(scene=None)
    world.step(WorldCommand(velocity=np.array([0.02, 0.0, 0.0])))
    robot.fail["SendTwistCommand"] = KServerException(3, 0, "connection lost")
    world.stop()  # the zero twist fails; Stop is still sent
    assert tail(robot, 2) == ["SendTwistCommand", "Stop"]
    assert robot.linear.tolist() == [0.0, 0.0, 0.0]


def test_the_watchdog_stops_the_arm_when_the_loop_stalls(make_world, robot, clock):
    world = make_world(KinovaConfig(watchdog_timeout_s=0.5))
    world.reset(scene=None)
    world.step(WorldCommand(velocity=np.array([0.04, 0.0, 0.0])))
    assert robot.linear[0] == pytest.approx(0.04)
    clock.t += 0.3
    assert not world.watchdog.check()  # within the limit: still moving
    assert robot.linear[0] == pytest.approx(0.04)
    clock.t += 0.4  # the loop has been silent 0.7 s
    deadline = time.monotonic() + 5.0
    while world.watchdog.trips == 0 and time.monotonic() < deadline:
        time.sleep(0.02)  # the watchdog's own thread notices it
    assert world.watchdog.trips == 1
    assert tail(robot, 2) == ["SendTwistCommand", "Stop"]
    assert robot.linear.tolist() == [0.0, 0.0, 0.0]
    assert any(text.startswith("watchdog: no control tick") for _, text in world.events)
    # It fires once per stall, and a stopped arm arms nothing.
    clock.t += 5.0
    assert not world.watchdog.check()


def test_the_watchdog_thread_fires_on_the_real_clock(connection, robot):
    world = KinovaWorld(connection, KinovaConfig(watchdog_timeout_s=0.1))
    try:
        robot.clock = time.monotonic
        robot._t = time.monotonic()
        world.arm.send_twist(np.array([0.01, 0.0, 0.0]))
        world.watchdog.kick()
        time.sleep(0.5)
        assert world.watchdog.trips == 1
        assert robot.names()[-1] == "Stop"
    finally:
        world.close()


def test_experimenter_keys_confirm_success_or_mark_failure(make_world):
    class Keys:
        def __init__(self, keys):
            self.keys = list(keys)
            self.closed = 0

        def poll(self):
            return self.keys.pop(0) if self.keys else None

        def close(self):
            self.closed += 1

    made: list[Keys] = []

    def factory():
        made.append(Keys([None, "x", "s"]))
        return made[-1]

    world = make_world(task_keys=factory)
    world.reset(scene=None)
    world.step(WorldCommand())
    assert world.status().state is TaskState.RUNNING  # no key
    assert world.status().state is TaskState.RUNNING  # an unknown key is ignored
    world.step(WorldCommand())
    status = world.status()
    assert status.state is TaskState.SUCCESS and world.success_time == pytest.approx(0.2)
    world.stop()
    assert made[0].closed == 1  # the terminal leaves single-key mode when the attempt ends
    world.reset(scene=None)
    assert world.status().state is TaskState.RUNNING
    world.mark_failure("object dropped")
    assert world.status().reason == "object dropped"


def test_orientation_hold_turns_back_towards_the_reset_orientation(make_world, robot):
    world = make_world(KinovaConfig(orientation_gain_per_s=2.0, max_angular_deg_s=10.0))
    world.reset(scene=None)
    robot.q[6] += np.radians(5.0)  # the wrist drifted 5 degrees about the tool axis
    world.step(WorldCommand())  # observes the drift (the command uses the last observation)
    world.step(WorldCommand())
    first = twists(robot)[-1]["twist"]
    w = np.array([first["angular_x"], first["angular_y"], first["angular_z"]])
    assert 0 < np.linalg.norm(w) <= 10.0 + 1e-9
    from scipy.spatial.transform import Rotation

    def error_deg():
        r = world._reference_rotation @ robot.tool_pose()[:3, :3].T
        return np.degrees(np.linalg.norm(Rotation.from_matrix(r).as_rotvec()))

    # One tick of correction so far, at most the 10 deg/s cap (the joints accelerate into it): 5 -> 4 to 4.5 degrees.
    assert 3.95 <= error_deg() <= 4.5
    for _ in range(40):
        world.step(WorldCommand())
    assert error_deg() < 0.2


def test_make_kinova_world_reads_the_protocol_and_args(clock, robot, d435i):
    paper = load_protocol(PROTOCOLS / "paper.toml")
    protocol = dataclasses.replace(paper, control_rate_hz=30.0, speed_m_s=0.04,
                                   camera=dataclasses.replace(paper.camera, width=424, height=240))
    args = {"kinova_ip": "10.0.0.7", "kinova_username": "lab", "kinova_password": "s3cret", "watchdog_s": 0.3,
            "experimenter_keys": False}
    world = make_kinova_world(protocol, args, clock=clock, sleep=clock.sleep)
    try:
        assert world.control_rate_hz == 30.0 and world.config.speed_m_s == 0.04
        assert world.config.watchdog_timeout_s == 0.3
        assert world.camera is not None and world.camera.intrinsics.width == 424
        assert world.info["camera_serial"] == "FAKE-D435I-0001"
    finally:
        world.close()
    with pytest.raises(UserError, match=r"above the Gen3's 0\.5 m/s"):
        make_kinova_world(dataclasses.replace(paper, speed_m_s=0.9), args, clock=clock)


def test_make_kinova_world_takes_lab_settings_from_the_environment(monkeypatch, clock, robot):
    monkeypatch.setenv("VOSA_HAND_EYE", "0.04 0.05 0.03 0 0 180")
    monkeypatch.setenv("VOSA_KINOVA_HOME_ACTION", "Retract")
    args = {"kinova_ip": "10.0.0.7", "kinova_username": "lab", "kinova_password": "s3cret", "camera": "none",
            "experimenter_keys": False}
    world = make_kinova_world(KinovaConfig(), args, clock=clock, sleep=clock.sleep)
    try:
        np.testing.assert_allclose(world.config.flange_T_camera[:3, 3], [0.04, 0.05, 0.03])
        np.testing.assert_allclose(np.diag(world.config.flange_T_camera[:3, :3]), [-1, -1, 1], atol=1e-12)
        world.reset(scene=None)
        executed = [p for _, n, p in robot.calls if n == "ExecuteActionFromReference"]
        assert executed[-1]["identifier"] == 2  # "Retract"
    finally:
        world.close()
    monkeypatch.setenv("VOSA_HAND_EYE", "1 2")
    with pytest.raises(UserError, match="VOSA_HAND_EYE: expected 6 numbers"):
        make_kinova_world(KinovaConfig(), args, clock=clock)


def test_terminal_keys_read_single_keys_on_a_tty_and_lines_on_a_pipe():
    import os
    import pty
    import termios

    from study.worlds.hardware_common import TerminalTaskKeys

    r, w = os.pipe()
    with os.fdopen(r) as stream:
        keys = TerminalTaskKeys(stream, hint=None)
        assert keys.poll() is None  # nothing typed: no wait
        os.write(w, b"s\n")
        assert keys.poll() == "s"
        keys.close()
    os.close(w)
    leader, follower = pty.openpty()
    try:
        before = termios.tcgetattr(follower)
        with os.fdopen(os.dup(follower)) as stream:
            keys = TerminalTaskKeys(stream, hint=None)
            assert not termios.tcgetattr(follower)[3] & termios.ICANON  # single keys, no Enter needed
            os.write(leader, b"f")
            assert keys.poll() == "f"
            keys.close()
        assert termios.tcgetattr(follower) == before  # the terminal is given back as it was
    finally:
        os.close(leader)
        os.close(follower)


def test_an_arm_left_in_fault_is_one_line_and_stopped(make_world, robot):
    world = make_world(KinovaConfig(clear_faults_on_reset=False))
    robot.inject_fault()
    with pytest.raises(WorldInterrupted, match="the arm is in fault") as err:
        world.reset(scene=None)
    assert "\n" not in str(err.value)
    assert tail(robot, 1) == ["Stop"]


def test_a_move_that_takes_too_long_is_stopped_and_interrupts(make_world, robot):
    from dataclasses import replace

    world = make_world()
    world.reset(scene=None)
    world.config = replace(world.config, home_timeout_s=0.5, backoff_s=0.0)
    world.step(WorldCommand(velocity=np.array([0.0, 0.05, 0.0])))
    robot.action_speed = np.radians(0.1)  # the move crawls
    world.step(WorldCommand(go_home=True))
    with pytest.raises(WorldInterrupted, match=r"did not reach the sensing pose within 0\.5 s"):
        for _ in range(20):
            world.step(WorldCommand())
    assert "Stop" in robot.names()[-4:] and robot.action is None


def test_reset_takes_the_world_contracts_keywords_and_the_robot_has_no_ground_truth(make_world):
    world = make_world()
    obs = world.reset(None, seed=7, time_limit_s=0.2)
    for _ in range(5):
        obs = world.step(WorldCommand())
    # The limit is the trial loop's to enforce: the arm judges no task, and knows the objects only by camera.
    assert obs.time > 0.2 and world.status().state is TaskState.RUNNING
    assert world.ground_truth() is None
    with pytest.raises(TypeError):
        world.reset(None, 7)
