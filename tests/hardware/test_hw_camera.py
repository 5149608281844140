"""The RealSense backend against the fake pyrealsense2, and the camera pose composed by the Kinova world."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from study.errors import UserError
from study.worlds.base import WorldCommand
from study.worlds.gen3 import GEN3_CAMERA_MOUNT, gen3_forward_kinematics
from study.worlds.hardware_common import AUTHORS_FLANGE_T_CAMERA, parse_transform
from study.worlds.kinova import KinovaConfig
from study.worlds.realsense import RealSenseCamera, RealSenseConfig

# Joint angles in degrees as the Gen3 reports them (0..360): Kinova's factory positions and three arbitrary
# reachable configurations over the study's workspace.
RECORDED_DEG = [
    (0.0, 15.0, 180.0, 230.0, 0.0, 55.0, 90.0),  # Home
    (0.0, 340.0, 180.0, 214.0, 0.0, 310.0, 90.0),  # Retract
    (0.0, 330.0, 180.0, 212.0, 0.0, 245.0, 90.0),  # Packaging
    (25.0, 40.0, 170.0, 250.0, 10.0, 70.0, 100.0),
    (340.0, 30.0, 195.0, 240.0, 355.0, 45.0, 60.0),
    (10.0, 55.0, 180.0, 265.0, 0.0, 80.0, 90.0),
]


def test_the_documented_mount_is_the_simulations_mount():
    np.testing.assert_array_equal(AUTHORS_FLANGE_T_CAMERA, GEN3_CAMERA_MOUNT)


@pytest.mark.parametrize("source", ["feedback", "fk"])
@pytest.mark.parametrize("tool", [(0.0, 0.0, 0.12, 0.0, 0.0, 0.0), (0.01, -0.02, 0.15, 0.0, 0.0, 30.0)])
def test_camera_pose_matches_our_forward_kinematics_on_recorded_joint_angles(clock, connection, source, tool, d435i):
    from kortex_api import _fake_robot

    from study.worlds.kinova import KinovaWorld

    robot = _fake_robot.add_robot(_fake_robot.FakeGen3(ip="10.0.0.7", username="lab", password="s3cret",
                                                       clock=clock, tool_transform=tool))
    config = KinovaConfig(camera_pose_source=source)
    world = KinovaWorld(connection, config, RealSenseConfig(width=424, height=240), clock=clock, sleep=clock.sleep)
    try:
        flange_T_tool = parse_transform(" ".join(str(v) for v in tool), "tool")
        for q_deg in RECORDED_DEG:
            robot.q = np.radians(np.array(q_deg))
            world.step(WorldCommand())  # a tick at rest first: the frame's capture time falls between two samples
            obs = world.step(WorldCommand(), want_frame=True)
            q = np.radians(np.array(q_deg))
            expected_camera = gen3_forward_kinematics(q) @ GEN3_CAMERA_MOUNT
            np.testing.assert_allclose(obs.frame.base_T_camera, expected_camera, atol=1e-3)
            # The reported end effector is the arm's tool frame: flange (our FK) times the tool transform.
            np.testing.assert_allclose(obs.ee_position, (gen3_forward_kinematics(q) @ flange_T_tool)[:3, 3],
                                       atol=1e-3)
            np.testing.assert_allclose(np.degrees(obs.joint_positions) % 360, np.array(q_deg) % 360, atol=1e-6)
    finally:
        world.close()


def test_camera_pose_uses_the_configured_hand_eye_transform(make_world, robot, d435i):
    hand_eye = parse_transform("0.05 0.0 0.02 0 0 90", "--hand-eye")
    world = make_world(KinovaConfig(flange_T_camera=hand_eye), RealSenseConfig(width=424, height=240))
    world.reset(scene=None)
    obs = world.step(WorldCommand(), want_frame=True)
    np.testing.assert_allclose(obs.frame.base_T_camera, gen3_forward_kinematics(obs.joint_positions) @ hand_eye,
                               atol=1e-3)


def test_frames_in_the_world_carry_world_time_metres_and_device_intrinsics(make_world, robot, d435i):
    world = make_world(camera=RealSenseConfig(width=640, height=480))
    world.reset(scene=None)
    obs = world.step(WorldCommand(), want_frame=False)
    assert obs.frame is None  # no frame unless asked
    obs = world.step(WorldCommand(), want_frame=True)
    f = obs.frame
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.float32
    assert f.intrinsics.fx == pytest.approx(615.3) and f.intrinsics.cx == pytest.approx(321.2)
    assert f.depth[239, 321] == pytest.approx(0.40, abs=1e-3)  # the box, in metres
    assert f.depth[5, 5] == pytest.approx(0.50, abs=1e-3)  # the plane
    # The frame's time is its capture time on the world clock: at or just before the observation.
    assert obs.time - 1.0 / 30 - 1e-6 <= f.time <= obs.time + 1e-6


def test_depth_is_aligned_to_colour(d435i):
    with RealSenseCamera(RealSenseConfig(width=640, height=480), clock=d435i.clock) as camera:
        capture = camera.latest()
    red = (capture.rgb[..., 0] == 200) & (capture.rgb[..., 1] == 30)
    near = np.isclose(capture.depth, 0.40, atol=1e-3)
    assert red.sum() > 1000
    # Aligned: the box's depth pixels are exactly its colour pixels (the raw depth stream has other
    # intrinsics and a 15 mm baseline, so it would not match).
    np.testing.assert_array_equal(near, red)


def test_intrinsics_depth_scale_and_info_come_from_the_device(d435i):
    d435i.depth_scale = 0.0001  # 0.1 mm per unit (a D435i's high-accuracy setting)
    d435i.plane_depth_m = 0.6
    with RealSenseCamera(RealSenseConfig(width=424, height=240), clock=d435i.clock) as camera:
        k = camera.intrinsics
        capture = camera.latest()
        info = camera.info
    assert (k.width, k.height) == (424, 240)
    assert k.fx == pytest.approx(615.3 / 2) and k.cy == pytest.approx(238.7 / 2)
    assert k.cx == pytest.approx(321.2 / 2 + (424 - 320) / 2)
    assert capture.intrinsics == k
    assert capture.depth[2, 2] == pytest.approx(0.6, abs=1e-4)
    assert camera.depth_scale_m == 0.0001
    assert info["serial"] == "FAKE-D435I-0001" and info["firmware"] == "5.15.1" and info["usb"] == "3.2"


def test_a_resolution_the_camera_lacks_is_streamed_larger_and_downscaled(d435i):
    from study.worlds.realsense import stream_mode_for

    assert stream_mode_for(320, 240) == (640, 480)  # the simulation's default; no D435i depth mode
    assert stream_mode_for(424, 240) == (424, 240)
    assert stream_mode_for(212, 120) == (424, 240)
    with RealSenseCamera(RealSenseConfig(width=320, height=240), clock=d435i.clock) as camera:
        capture = camera.latest()
    k = capture.intrinsics
    assert (k.width, k.height) == (320, 240) and capture.rgb.shape == (240, 320, 3)
    assert k.fx == pytest.approx(615.3 / 2) and k.cx == pytest.approx(321.2 / 2)
    np.testing.assert_allclose(np.unique(capture.depth), [0.4, 0.5], atol=1e-6)  # nearest: no blended depths
    red = (capture.rgb[..., 0] > 150) & (capture.rgb[..., 1] < 60)
    assert abs(int(red.sum()) - int(np.isclose(capture.depth, 0.4).sum())) < 60


def test_latest_returns_the_newest_frame_and_timestamps_in_seconds(clock, d435i):
    camera = RealSenseCamera(RealSenseConfig(width=424, height=240, fps=30), clock=clock)
    camera.open()
    try:
        first = camera.latest()
        clock.t += 0.5  # 15 frames later; the pipeline kept only the newest
        second = camera.latest()
        assert second.frame_number - first.frame_number == 15
        assert second.device_time_s - first.device_time_s == pytest.approx(0.5)
        assert first.device_time_s == pytest.approx(1.7e9)  # librealsense's milliseconds, in seconds
        # Mapped onto the caller's clock: the device time plus the smallest receive delay seen.
        assert second.capture_time_s == pytest.approx(second.host_time_s, abs=1.0 / 30)
        assert second.capture_time_s <= second.host_time_s + 1e-9
    finally:
        camera.close()


def test_hole_filling_and_spatial_filter_are_options_off_by_default(d435i):
    d435i.invalid_columns = 20
    with RealSenseCamera(RealSenseConfig(width=424, height=240), clock=d435i.clock) as camera:
        raw = camera.latest().depth
    assert (raw[:, :20] == 0).all()  # holes stay holes by default
    with RealSenseCamera(RealSenseConfig(width=424, height=240, hole_filling=True), clock=d435i.clock) as camera:
        filled = camera.latest().depth
    assert (filled > 0).all()
    assert filled[5, 5] == pytest.approx(0.5, abs=1e-3)
    with RealSenseCamera(RealSenseConfig(width=424, height=240, spatial_filter=True), clock=d435i.clock) as camera:
        smoothed = camera.latest().depth
    edge = np.abs(smoothed - raw) > 1e-3
    assert edge.any() and edge.mean() < 0.05  # smoothing changes the box's edges only


def test_missing_pyrealsense2_gives_a_one_line_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(UserError) as err:
        RealSenseCamera().open()
    message = str(err.value)
    assert message.startswith("pyrealsense2 is not installed") and "pip install pyrealsense2" in message
    assert "\n" not in message


def test_no_camera_a_wrong_serial_or_an_unsupported_mode_are_clear_errors(d435i):
    import pyrealsense2 as rs

    with pytest.raises(UserError, match="no RealSense camera with serial 123"):
        RealSenseCamera(RealSenseConfig(serial="123")).open()
    with pytest.raises(UserError, match="cannot stream depth and colour at 640x480 25 fps"):
        RealSenseCamera(RealSenseConfig(width=640, height=480, fps=25)).open()
    rs.DEVICES.clear()
    with pytest.raises(UserError, match="no RealSense camera found"):
        RealSenseCamera().open()


def test_parse_transform_accepts_kortex_poses_and_matrices_and_rejects_the_rest():
    t = parse_transform("0.038, 0.05639, 0.03195, 0, 0, 180", "--hand-eye")
    np.testing.assert_allclose(t, AUTHORS_FLANGE_T_CAMERA, atol=1e-12)
    m = parse_transform(" ".join(str(v) for v in AUTHORS_FLANGE_T_CAMERA.ravel()), "--hand-eye")
    np.testing.assert_array_equal(m, AUTHORS_FLANGE_T_CAMERA)
    with pytest.raises(UserError, match="--hand-eye: expected 6 numbers"):
        parse_transform("1 2 3", "--hand-eye")
    with pytest.raises(UserError, match="not a rigid transform"):
        parse_transform(" ".join(["2"] * 16), "--hand-eye")
    with pytest.raises(UserError, match="expected 6 numbers"):
        parse_transform("a b c d e f", "--hand-eye")
