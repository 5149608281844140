"""Issue 23, the real Kinova on day one: one test (or more) per point, against the stricter fakes.

1 the authors' sensing pose; 2 faults, the e-stop and a lost link mid-attempt; 3 ClearFaults waits for ready;
4 an unplugged controller or camera interrupts; 5 a watchdog that can always stop, a bounded close; 6 Y right
after a stop; 7 the camera extrinsic's frame, the capture time, the colour stream's distortion; 8 the fakes.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from study.scenes import load_scene
from study.worlds.base import WorldCommand, WorldInterrupted
from study.worlds.gen3 import GEN3_CAMERA_MOUNT, gen3_forward_kinematics
from study.worlds.hardware_common import AUTHORS_FLANGE_T_CAMERA
from study.worlds.kinova import KinovaConfig
from study.worlds.kinova_motion import AUTHORS_SENSING_JOINTS_DEG
from study.worlds.realsense import CameraCapture, RealSenseCamera, RealSenseConfig
from vosa.camera import CameraIntrinsics

SCENES = Path(__file__).resolve().parents[2] / "protocols" / "scenes"
# The familiarisation file's other (commented-out) angles: a scene whose sensing pose is not the authors' usual.
OTHER_POSE_DEG = (8.863, 46.487, 187.919, 248.36, 15.302, 69.849, 78.489)
FORWARD = np.array([0.05, 0.0, 0.0])


def attempt(world, script: str, time_limit_s: float = 30.0):
    from study.inputs.scripted import ScriptedDevice, parse_script
    from study.trial import run_attempt
    from vosa.assistance import make_policy

    device = ScriptedDevice(parse_script(script))
    with device:
        return run_attempt(world, device, make_policy("teleop"), None, control_rate_hz=10.0, perception_rate_hz=2.0,
                           time_limit_s=time_limit_s, on_sample=lambda row: None, on_intents=lambda t, s: None)


def wrapped_deg(q_rad) -> np.ndarray:
    return np.degrees(np.asarray(q_rad)) % 360.0


# -- 1 the sensing pose ---------------------------------------------------------------------------------------
def test_reset_backs_off_then_moves_to_the_scenes_sensing_pose_where_the_camera_sees_the_table(make_world, robot,
                                                                                               d435i):
    scene = load_scene(SCENES / "pick_and_place.toml")
    world = make_world(camera=RealSenseConfig(width=424, height=240))
    world.reset(scene)
    calls = robot.calls
    i_exec = next(i for i, (_, n, _) in enumerate(calls) if n == "ExecuteAction")
    backoff = [p["twist"] for _, n, p in calls[:i_exec] if n == "SendTwistCommand" and p["twist"]["linear_z"] > 0]
    # The authors' back-off: -x and +z, linear only, for 3 s of 10 Hz ticks, before the joint move.
    assert len(backoff) == pytest.approx(30, abs=1)
    assert all(t["linear_x"] < 0 and t["linear_y"] == 0 and t["angular_z"] == 0 for t in backoff)
    sent = [a["value"] for a in calls[i_exec][2]["reach_joint_angles"]["joint_angles"]["joint_angles"]]
    np.testing.assert_allclose(sent, np.degrees(scene.sensing_joints) % 360, atol=1e-9)
    np.testing.assert_allclose(wrapped_deg(robot.q), AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)
    # The camera where the simulation puts it (about (0.18, 0.44, 0.15) m, over the objects), not Home's 0.49 m up.
    frame = world.step(WorldCommand(), want_frame=True).frame
    np.testing.assert_allclose(frame.base_T_camera[:3, 3], [0.18, 0.44, 0.15], atol=0.02)
    np.testing.assert_allclose(frame.base_T_camera, gen3_forward_kinematics(scene.sensing_joints) @ GEN3_CAMERA_MOUNT,
                               atol=2e-3)


def test_the_move_goes_to_whatever_angles_the_scene_gives_and_y_goes_there_too(make_world, robot):
    scene = dataclasses.replace(load_scene(SCENES / "pick_and_place.toml"),
                                sensing_joints=np.radians(np.array(OTHER_POSE_DEG)))
    world = make_world()
    world.reset(scene)
    np.testing.assert_allclose(wrapped_deg(robot.q), OTHER_POSE_DEG, atol=1e-6)
    for _ in range(10):
        world.step(WorldCommand(velocity=FORWARD))
    obs = world.step(WorldCommand(go_home=True))
    while obs.homing:
        obs = world.step(WorldCommand())
    np.testing.assert_allclose(wrapped_deg(robot.q), OTHER_POSE_DEG, atol=1e-6)


def test_check_drives_to_the_sensing_pose_and_verifies_it_only_after_a_yes(robot, clock):
    from study.commands.check import check_kinova

    options = {"kinova_ip": "10.0.0.7", "kinova_username": "lab", "kinova_password": "s3cret"}
    lines: list[str] = []
    no = check_kinova(options, sensing_pose=True, confirm=lambda q: False, echo=lines.append, clock=clock,
                      sleep=clock.sleep)
    assert no.ok and "sensing pose skipped" in no.detail and "ExecuteAction" not in robot.names()
    assert any("from the authors' sensing pose" in line for line in lines)
    result = check_kinova(options, sensing_pose=True, confirm=lambda q: True, echo=lines.append, clock=clock,
                          sleep=clock.sleep)
    assert result.ok, result.detail
    assert "sensing pose within 0.00 deg" in result.detail
    np.testing.assert_allclose(wrapped_deg(robot.q), AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)
    assert any("camera at (0.1" in line for line in lines)


def test_check_fails_the_pose_when_the_arm_disagrees_with_our_kinematics(clock, connection):
    from kortex_api import _fake_robot

    from study.commands.check import check_kinova

    # A tool transform configured 3 cm too short: the flange taken from the tool pose lands off our kinematics.
    _fake_robot.add_robot(_fake_robot.FakeGen3(ip="10.0.0.7", username="lab", password="s3cret", clock=clock,
                                               sleep=clock.advance, tool_transform=(0.0, 0.0, 0.12, 0, 0, 0)))
    robot = _fake_robot.ROBOTS["10.0.0.7"]
    robot.tool_transform = (0.0, 0.0, 0.09, 0.0, 0.0, 0.0)  # what the arm reports; it moves with the real 0.12 m
    options = {"kinova_ip": "10.0.0.7", "kinova_username": "lab", "kinova_password": "s3cret"}
    result = check_kinova(options, sensing_pose=True, confirm=lambda q: True, echo=lambda s: None, clock=clock,
                          sleep=clock.sleep)
    assert not result.ok and "from where our Gen3 kinematics puts it" in result.detail


# -- 2 faults, the emergency stop, another session, a lost link: interruptions --------------------------------
def test_a_fault_of_the_arms_own_mid_attempt_interrupts_it_with_one_line(make_world, robot, clock):
    world = make_world()
    robot.fault_at(clock() + 15.0)  # after the reset's back-off and move, during the attempt
    result = attempt(world, "0.0, stick=(0,-1)\n")
    assert result.outcome == "interrupted"
    assert result.reason.startswith("the arm is in fault") and "vosa-study run" in result.reason
    assert "\n" not in result.reason and result.completion_time_s < 30.0
    assert robot.linear.tolist() == [0.0, 0.0, 0.0]


def test_an_arm_that_ignores_twists_while_faulted_is_caught_by_the_state_read_not_the_time_limit(make_world, robot,
                                                                                                  clock):
    class FaultKeys:  # the fault comes 1 s into the attempt (after its reset)
        def __init__(self) -> None:
            robot.fault_at(clock() + 1.0)

        def poll(self) -> None:
            return None

    world = make_world(task_keys=FaultKeys)
    robot.check_motion = lambda: None  # twists are taken without an error, and do nothing: the arm is braked
    result = attempt(world, "0.0, stick=(0,-1)\n", time_limit_s=10.0)
    assert result.outcome == "interrupted" and result.reason.startswith("the arm is in fault")
    assert result.completion_time_s == pytest.approx(1.0, abs=0.25)


def test_the_emergency_stop_mid_attempt_says_to_release_it(make_world, robot, clock):
    world = make_world()
    world.reset(None)
    world.step(WorldCommand(velocity=FORWARD))
    robot.press_estop()
    with pytest.raises(WorldInterrupted, match="emergency stop is pressed: release it"):
        world.step(WorldCommand(velocity=FORWARD))
    assert np.all(robot.qdot == 0.0)


def test_another_session_taking_control_interrupts_instead_of_a_traceback(make_world, robot):
    world = make_world()
    world.reset(None)
    robot.take_control()
    with pytest.raises(WorldInterrupted, match="another session took control of the arm"):
        world.step(WorldCommand(velocity=FORWARD))


def test_a_lost_link_mid_attempt_interrupts_in_bounded_time(make_world, robot, clock):
    world = make_world()
    world.reset(None)
    world.step(WorldCommand(velocity=FORWARD))
    robot.lose_link()
    start = clock()
    with pytest.raises(WorldInterrupted, match="the link to the arm was lost"):
        world.step(WorldCommand(velocity=FORWARD))
    # One request waited out its time-out; the stop after it sent nothing more into the dead link.
    assert clock() - start <= 10.0 + 0.2
    assert world.arm.link_lost


def test_run_resumes_after_the_emergency_stop_is_released(tmp_path, clock, robot, d435i):
    from study.inputs.scripted import ScriptedDevice, parse_script
    from study.protocol import load_protocol
    from study.session import SessionEnd, run_session
    from study.storage import StudyStore
    from study.survey import TerminalIO
    from study.worlds.kinova import make_kinova_world
    from tests.hardware.test_hw_session import ARGS, PROTOCOL, SCRIPT, ExperimenterKeys

    protocol = load_protocol(PROTOCOL)
    db = tmp_path / "hardware.db"
    with StudyStore.create(db, protocol) as store:
        store.enroll("P01")

    class EstopKeys:
        """The emergency stop is pressed 1 s into the attempt (instead of the experimenter's success key)."""

        def __init__(self) -> None:
            self.start = clock()

        def poll(self) -> None:
            if clock() - self.start >= 1.0 and not robot.estop:
                robot.press_estop()

    keys = [EstopKeys]

    def world_factory(p):
        return make_kinova_world(p, ARGS, clock=clock, sleep=clock.sleep, task_keys=lambda: keys[0]())

    def session(lines):
        import io

        out = io.StringIO()
        terminal = TerminalIO(io.StringIO("".join(f"{line}\n" for line in lines)), out)
        with StudyStore.open(db) as store:
            outcome = run_session(store, "P01", world_factory, lambda c: ScriptedDevice(parse_script(SCRIPT)),
                                  terminal)
            return outcome, store.attempts("P01"), out.getvalue()

    outcome, attempts, text = session([""])
    assert outcome.end is SessionEnd.INTERRUPTED
    assert [(a.outcome, a.reason.split(":")[0]) for a in attempts] == [
        ("interrupted", "the arm's emergency stop is pressed")]
    assert "release it, clear the fault" in text and "run the same command again to resume" in text
    robot.release_estop()  # the experimenter releases it; the next run's reset clears the fault and waits
    keys[0] = lambda: ExperimenterKeys(clock)  # type: ignore[assignment,return-value]
    lines = [""] + ["s", "5", "3", "y"] * 3 + ["II", "steady", "y"]
    outcome, attempts, text = session(lines)
    assert outcome.end is SessionEnd.COMPLETED, text
    assert [a.outcome for a in attempts] == ["interrupted"] + ["success"] * 4


# -- 3 ClearFaults waits until the arm reports ready -----------------------------------------------------------
def test_reset_waits_after_clear_faults_until_the_arm_is_ready(make_world, robot, clock):
    world = make_world()
    robot.inject_fault()
    world.reset(None)
    calls = robot.calls
    t_clear = next(t for t, n, _ in calls if n == "ClearFaults")
    after = [(t, n) for t, n, _ in calls if t >= t_clear and n in ("SetServoingMode", "SendTwistCommand",
                                                                      "ExecuteAction", "SendGripperCommand")]
    # Kinova's arm leaves the fault 2.5 s after ClearFaults (the fake, as the real one, is asynchronous).
    assert after and after[0][0] - t_clear >= robot.clear_faults_delay_s - 1e-9
    assert "GetArmState" in [n for t, n, _ in calls if t > t_clear]
    np.testing.assert_allclose(wrapped_deg(robot.q), AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)


def test_a_fault_that_does_not_clear_is_an_interruption_that_names_the_emergency_stop(make_world, robot):
    world = make_world()
    robot.press_estop()
    with pytest.raises(WorldInterrupted, match=r"did not clear within 5 s: the arm's emergency stop is pressed"):
        world.reset(None)


# -- 4 an unplugged controller or camera is an interruption -------------------------------------------------
def test_an_unplugged_controller_is_an_interruption_not_the_participants_failure(make_world, robot):
    from study.trial import DISCONNECTED

    result = attempt(make_world(), "0.0, stick=(0,-1)\n0.8, unplug\n")
    assert (result.outcome, result.reason) == ("interrupted", DISCONNECTED)


def test_an_unplugged_camera_mid_attempt_is_an_interruption(make_world, robot, d435i):
    world = make_world(camera=RealSenseConfig(width=424, height=240))
    world.reset(None)
    assert world.step(WorldCommand(velocity=FORWARD), want_frame=True).frame is not None
    d435i.unplug()
    with pytest.raises(WorldInterrupted, match=r"the RealSense camera sent no frame.*check its USB cable"):
        world.step(WorldCommand(velocity=FORWARD), want_frame=True)
    assert robot.names()[-2:] == ["SendTwistCommand", "Stop"] and robot.linear.tolist() == [0.0, 0.0, 0.0]


# -- 5 the watchdog can always stop the arm; the close is bounded -------------------------------------------
def test_the_watchdog_stops_the_arm_while_the_control_loop_hangs_inside_a_twist(make_world, robot, clock):
    world = make_world()
    world.reset(None)
    world.step(WorldCommand(velocity=FORWARD))
    released = robot.hang("SendTwistCommand")
    loop = threading.Thread(target=lambda: world.step(WorldCommand(velocity=FORWARD)), daemon=True)
    loop.start()
    time.sleep(0.05)  # the loop is now blocked inside SendTwistCommand
    hung_at = len(robot.calls)
    clock.t += world.watchdog.timeout_s + 0.1  # the watchdog's own thread notices the stall
    deadline = time.monotonic() + 1.0
    while "Stop" not in robot.names()[hung_at:] and time.monotonic() < deadline:
        time.sleep(0.01)
    stopped_while_hung = "Stop" in robot.names()[hung_at:]
    released.set()
    loop.join(timeout=5.0)
    assert stopped_while_hung  # the Stop went out while the twist still hung, not after it
    assert world.watchdog.trips == 1
    # The hung twist landed late and the loop kicked the watchdog again: if it ticks no more, the arm stops again.
    clock.t += world.watchdog.timeout_s + 0.1
    deadline = time.monotonic() + 1.0
    while world.watchdog.trips < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert world.watchdog.trips == 2 and robot.linear.tolist() == [0.0, 0.0, 0.0]


def test_a_lost_link_during_reset_is_an_interruption_not_a_client_exception(make_world, robot):
    world = make_world()
    robot.lose_link()
    with pytest.raises(WorldInterrupted, match="the link to the arm was lost"):
        world.reset(None)


def test_close_after_a_lost_link_ends_within_about_a_second(make_world, robot, clock):
    world = make_world()
    world.reset(None)
    robot.lose_link()
    start = clock()
    world.close()
    # At most one short-timeout stop went out (0.5 s each); unsubscribe and close-session were not waited out.
    assert clock() - start <= 1.0 + 1e-6
    assert robot.names()[-1] == "TCPTransport.disconnect"


# -- 6 Y right after a stop waits for the arm to be still ---------------------------------------------------
@pytest.mark.parametrize("no_backoff", [False, True])
def test_y_right_after_moving_waits_for_the_arm_to_be_still_and_reaches_the_pose(make_world, robot, no_backoff):
    # Without the back-off the joint move follows the stop at once: the sharpest case.
    world = make_world(KinovaConfig(backoff_s=0.0) if no_backoff else None)
    world.reset(None)
    robot.action_speed = np.radians(60.0)
    for _ in range(10):
        world.step(WorldCommand(velocity=np.array([0.0, 0.05, 0.0])))
    moving_at_start = []
    original = robot.start_joint_move

    def watched(identifier, target):
        moving_at_start.append(robot.moving())
        original(identifier, target)

    robot.start_joint_move = watched
    obs = world.step(WorldCommand(go_home=True))
    ticks = 0
    while obs.homing:
        obs = world.step(WorldCommand())
        ticks += 1
        assert ticks < 200
    assert moving_at_start == [False]  # started once, from rest: no CONTROL_WRONG_STARTING_SPEED
    np.testing.assert_allclose(wrapped_deg(robot.q), AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)


def test_a_refused_start_is_settled_and_started_again(make_world, robot):
    # A lax stillness on a slowly braking arm: the arm refuses the first starts, the world settles and retries.
    world = make_world(KinovaConfig(backoff_s=0.0, still_deg_s=5.0, start_retries=20))
    world.reset(None)
    robot.action_speed = np.radians(60.0)
    robot.joint_accel = 0.2
    for _ in range(10):
        world.step(WorldCommand(velocity=np.array([0.0, 0.05, 0.0])))
    robot.still_rad_s = 0.0005
    obs = world.step(WorldCommand(go_home=True))
    while obs.homing:
        obs = world.step(WorldCommand())
    assert robot.names().count("ExecuteAction") >= 3  # reset's, a refused one, the one that ran
    assert any("refused while the arm still moved" in text for _, text in world.events)
    np.testing.assert_allclose(wrapped_deg(robot.q), AUTHORS_SENSING_JOINTS_DEG, atol=1e-6)


# -- 7 the camera extrinsic: which frame, at which time, through which distortion ---------------------------
def test_the_authors_mount_is_relative_to_the_flange_not_the_tool_frame(make_world, robot, d435i):
    # Kinova's own wrist camera (ros_kortex, camera_color_frame on end_effector_link, the flange): rpy (pi, pi, 0)
    # and y 0.05639 m. The authors' numbers share both, so they are that frame, moved: relative to the flange.
    rpy_pi_pi_0 = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(AUTHORS_FLANGE_T_CAMERA[:3, :3], rpy_pi_pi_0, atol=1e-12)
    assert AUTHORS_FLANGE_T_CAMERA[1, 3] == pytest.approx(0.05639)
    world = make_world(camera=RealSenseConfig(width=424, height=240))  # the fake arm's tool: 0.12 m (a 2F-85)
    world.reset(None)
    world.step(WorldCommand())
    frame = world.step(WorldCommand(), want_frame=True).frame
    flange = robot.tool_pose() @ np.linalg.inv(robot.tool)
    np.testing.assert_allclose(frame.base_T_camera, flange @ AUTHORS_FLANGE_T_CAMERA, atol=1e-6)
    # On ros_kortex's tool frame (0.12 m further along the tool axis) it would sit 12 cm away.
    on_tool = robot.tool_pose() @ AUTHORS_FLANGE_T_CAMERA
    assert np.linalg.norm(on_tool[:3, 3] - frame.base_T_camera[:3, 3]) == pytest.approx(0.12, abs=1e-6)


class LaggingCamera(RealSenseCamera):
    """A camera whose frames were exposed ``lag_s`` before they are handed out."""

    def __init__(self, clock, lag_s: float) -> None:
        super().__init__(RealSenseConfig(width=64, height=48), clock=clock)
        self.lag_s = lag_s
        self.captures: list[float] = []

    def open(self) -> None:
        self.intrinsics = CameraIntrinsics(64, 48, 60.0, 60.0, 32.0, 24.0)

    def latest(self) -> CameraCapture:
        t = self._clock() - self.lag_s
        self.captures.append(t)
        assert self.intrinsics is not None
        return CameraCapture(rgb=np.zeros((48, 64, 3), np.uint8), depth=np.zeros((48, 64), np.float32),
                             intrinsics=self.intrinsics, device_time_s=t, host_time_s=t + self.lag_s,
                             capture_time_s=t, frame_number=0)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("source", ["feedback", "fk"])
def test_the_camera_pose_is_the_arms_at_the_frames_capture_time(make_world, robot, clock, source):
    from kortex_api._fake_robot import dh_forward_kinematics

    camera = LaggingCamera(clock, lag_s=0.08)
    world = make_world(KinovaConfig(camera_pose_source=source), camera=camera)
    world.reset(None)
    for _ in range(5):
        world.step(WorldCommand(velocity=FORWARD))
    frame = world.step(WorldCommand(velocity=FORWARD), want_frame=True).frame
    q = robot.q_at(camera.captures[-1])
    fk = gen3_forward_kinematics if source == "fk" else dh_forward_kinematics
    np.testing.assert_allclose(frame.base_T_camera[:3, 3], (fk(q) @ AUTHORS_FLANGE_T_CAMERA)[:3, 3], atol=3e-4)
    # At the tick's end the arm had moved on by 5 cm/s x 80 ms: the old composition was that far off.
    at_tick_end = (fk(robot.q) @ AUTHORS_FLANGE_T_CAMERA)[:3, 3]
    assert np.linalg.norm(at_tick_end - frame.base_T_camera[:3, 3]) > 3e-3


def test_the_colour_streams_distortion_is_undone(d435i):
    import pyrealsense2 as rs

    box = rs.FakeBox(0.15, 0.20, 0.10, 0.14, 0.40)  # near the image corner, where the distortion is largest
    d435i.boxes[:] = [box]
    d435i.color_coeffs = (0.12, -0.05, 0.002, -0.001, 0.01)
    with RealSenseCamera(RealSenseConfig(width=640, height=480)) as camera:
        capture = camera.latest()
    k = capture.intrinsics
    rows, cols = np.nonzero(np.all(capture.rgb == box.rgb, axis=-1))
    # The box's edges where the pinhole model of the same fx, fy, cx, cy projects its corners.
    expected = (k.fx * box.x0 / box.z + k.cx, k.fx * box.x1 / box.z + k.cx,
                k.fy * box.y0 / box.z + k.cy, k.fy * box.y1 / box.z + k.cy)
    np.testing.assert_allclose((cols.min(), cols.max() + 1, rows.min(), rows.max() + 1), expected, atol=1.5)
    assert np.all(capture.depth[rows, cols] == pytest.approx(0.40, abs=1e-3))
    assert camera.distortion == "inverse_brown_conrady"  # what check prints


# -- 8 the fakes are as strict as the arm --------------------------------------------------------------------
def test_the_fake_arm_is_as_strict_as_the_real_one(make_world, robot, clock):
    from kortex_api.Exceptions.KClientException import KClientException
    from kortex_api.Exceptions.KServerException import KServerException

    world = make_world(KinovaConfig(backoff_s=0.0))
    world.reset(None)
    arm = world.arm
    # SetServoingMode takes time on the arm.
    t = clock()
    arm.set_single_level_servoing()
    assert clock() - t == pytest.approx(robot.call_delays_s["SetServoingMode"])
    # Twists accelerate: the joints reach the commanded speed over several substeps, not at once.
    arm.send_twist(np.array([0.05, 0.0, 0.0]))
    clock.t += 0.02
    arm.feedback()
    first = np.abs(robot.qdot).max()
    clock.t += 0.3
    arm.feedback()
    assert 0 < first < np.abs(robot.qdot).max()
    # Stop decelerates: right after it the arm still moves, and a joint move is refused.
    arm.stop_motion()
    assert robot.moving()
    arm.start_joint_move(np.array(AUTHORS_SENSING_JOINTS_DEG))
    robot.wait_notifications()
    assert arm.action_result() == "ACTION_ABORT" and "CONTROL_WRONG_STARTING_SPEED" in arm.action_detail
    # Joint limits hold: a long twist drives joint 4 no further than 2.66 rad.
    robot.q[3] = 2.6
    robot.linear[:] = 0.0
    robot.qdot[:] = 0.0
    robot.qdot[3] = 1.0
    clock.t += 1.0
    arm.feedback()
    assert abs(robot.q[3]) <= 2.66 + 1e-9 and robot.qdot[3] == 0.0
    # A fault of its own; ClearFaults leaves it only after a delay; the e-stop holds it.
    robot.fault_at(clock() + 0.5)
    clock.t += 1.0
    assert arm.feedback().in_fault
    with pytest.raises(KServerException) as refused:
        arm.send_twist(np.zeros(3))
    assert refused.value.get_error_sub_code() == 22  # ROBOT_IN_FAULT
    assert arm.clear_faults(5.0, clock, clock.sleep) and clock() - t > robot.clear_faults_delay_s
    robot.press_estop()
    assert arm.feedback().estop and not arm.clear_faults(1.0, clock, clock.sleep)
    robot.release_estop()
    assert arm.clear_faults(5.0, clock, clock.sleep)
    # Another session in control; then a lost link: every request times out as a KClientException.
    robot.take_control()
    with pytest.raises(KServerException) as not_in_control:
        arm.send_twist(np.zeros(3))
    assert not_in_control.value.get_error_sub_code() == 130  # SESSION_NOT_IN_CONTROL
    robot.control_taken = False
    robot.lose_link()
    t = clock()
    with pytest.raises(KClientException):
        arm.feedback()
    assert clock() - t == pytest.approx(10.0)


def test_the_fake_camera_can_be_unplugged(d435i):
    import pyrealsense2 as rs

    pipeline = rs.pipeline()
    config = rs.config()
    config.enable_stream(rs.stream.depth, 640, 480, rs.format.z16, 30)
    config.enable_stream(rs.stream.color, 640, 480, rs.format.rgb8, 30)
    pipeline.start(config)
    assert pipeline.wait_for_frames(100)
    d435i.unplug()
    assert not pipeline.poll_for_frames()
    with pytest.raises(RuntimeError, match="didn't arrive"):
        pipeline.wait_for_frames(100)
