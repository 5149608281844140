"""The PyBullet world through the World interface: control, gripper, failures, camera, determinism.

The gripper is held level and pointing forward (the authors' orientation) from the authors' sensing pose.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pybullet as p
import pytest

from study.errors import UserError
from study.scenes import available_scenes, load_scene, scene_path, scene_perception_config
from study.worlds import gen3
from study.worlds.base import GripperCommand, Observation, TaskState, World, WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_render import DEPTH_MIN_M
from study.worlds.sim_scene import ROOM_FRONT_X_M
from study.worlds.sim_settings import FAST
from tests.support.scripted_operator import ScriptedOperator

# The FAST settings (quiet ticks kinematic), with the wrist frames' segmentation masks that the camera tests
# read (FAST's perception frames go without: VOSA never reads them). The grasps, pushes, tips and placements
# here hold in FAST; the default world (FULL) steps every tick, as these tests did before the settings.
FAST_WITH_MASKS = replace(FAST, name="fast with masks", wrist_segmentation=True)


@pytest.fixture(scope="module")
def world():
    w = PyBulletWorld(renderer="tiny", settings=FAST_WITH_MASKS)
    yield w
    w.close()


def _scene(name: str):
    return load_scene(scene_path(name))


def _drive_to(world: PyBulletWorld, obs: Observation, goal, speed=0.05, max_ticks=400) -> Observation:
    goal = np.asarray(goal, float)
    for _ in range(max_ticks):
        d = goal - obs.ee_position
        dist = np.linalg.norm(d)
        if dist < 0.002:
            return obs
        obs = world.step(WorldCommand(velocity=d / dist * min(speed, 2.0 * dist)))
    raise AssertionError(f"did not reach {goal}: at {obs.ee_position}")


def test_world_is_a_world(world):
    assert isinstance(world, World)
    assert world.dt == pytest.approx(0.1)


def _rotation(obs: Observation) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(obs.ee_orientation.tolist())).reshape(3, 3)


def _assert_level(obs: Observation) -> None:
    """The tool held at the sensing pose's orientation (within 1.5 degrees): tool axis along +x, fingers
    closing along y."""
    r = _rotation(obs)
    assert np.degrees(np.linalg.norm(gen3.rotation_error(gen3.LEVEL_TOOL_ROTATION, r))) < 1.5
    assert r[:, 2] @ np.array([1.0, 0, 0]) > 0.999 and r[:, 0] @ np.array([0, 1.0, 0]) > 0.999


def test_world_reset_puts_the_arm_at_the_authors_reset_pose_gripper_level(world):
    s = _scene("pick_and_place")
    obs = world.reset(s, seed=0)
    assert obs.time == 0.0 and not obs.gripper_closed and not obs.homing
    assert np.abs(obs.joint_positions - gen3.GEN3_SENSING_Q).max() < 5e-3
    assert np.linalg.norm(obs.ee_position - s.sensing_pose) < 2e-3
    assert obs.ee_position == pytest.approx([0.28, 0.40, 0.09], abs=0.01)
    _assert_level(obs)
    assert obs.joint_positions.shape == (7,)
    fk = gen3.gen3_forward_kinematics(obs.joint_positions, gen3.tcp_from_flange())
    assert np.linalg.norm(fk[:3, 3] - obs.ee_position) < 1e-3


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, -1, 0), (0, 0, -1), (0.6, 0.8, 0)])
def test_world_cartesian_velocity_tracked_within_10_percent(world, direction):
    s = _scene("pick_and_place")
    obs = world.reset(s, seed=0)
    obs = _drive_to(world, obs, [0.45, 0.30, 0.20], speed=0.1)
    v_cmd = 0.05 * np.asarray(direction, float) / np.linalg.norm(direction)
    for _ in range(5):  # settle into the motion
        obs = world.step(WorldCommand(velocity=v_cmd))
    start, t0 = obs.ee_position, obs.time
    for _ in range(20):
        obs = world.step(WorldCommand(velocity=v_cmd))
    v = (obs.ee_position - start) / (obs.time - t0)
    assert np.linalg.norm(v - v_cmd) < 0.1 * np.linalg.norm(v_cmd)
    _assert_level(obs)


def test_world_speed_cap_and_stop(world):
    s = _scene("pick_and_place")
    obs = world.reset(s, seed=0)
    start = obs.ee_position
    for _ in range(10):
        obs = world.step(WorldCommand(velocity=np.array([0.0, -1.0, 0.0])))  # 1 m/s asked
    assert np.linalg.norm(obs.ee_position - start) / obs.time <= world.speed_limit_m_s * 1.1
    stopped_at = obs.ee_position
    world.stop()
    world.stop()  # idempotent
    for _ in range(10):
        prev = obs.ee_position
        obs = world.step(WorldCommand())
    # It brakes from 0.1 m/s and settles where it was stopped.
    assert np.linalg.norm(obs.ee_position - stopped_at) < 3e-3
    assert np.linalg.norm(obs.ee_position - prev) < 5e-4


def test_world_closing_on_nothing_holds_nothing_and_a_level_grasp_from_the_front_holds(world):
    s = _scene("practice_teleop_grasp")
    obs = world.reset(s, seed=0)
    obs = world.step(WorldCommand(gripper=GripperCommand.CLOSE))
    assert obs.gripper_closed and world.ground_truth().held is None
    obs = world.step(WorldCommand(gripper=GripperCommand.OPEN))
    can = s.object("soup_can")
    grasp = can.grasp_point(s.table.height)  # its centre, at mid-height
    # In front of it at its mid-height, then forward: the can enters between the open fingers.
    obs = _drive_to(world, obs, grasp - np.array([0.10, 0.0, 0.0]), speed=0.1)
    obs = _drive_to(world, obs, grasp, speed=0.05)
    gt = world.ground_truth().objects["soup_can"]
    assert np.linalg.norm(gt.position[:2] - can.position) < 0.005 and gt.tilt_deg < 2  # not pushed
    obs = world.step(WorldCommand(gripper=GripperCommand.CLOSE))
    assert world.ground_truth().held == "soup_can"
    obs = _drive_to(world, obs, grasp + np.array([-0.05, -0.05, 0.07]), speed=0.1)
    gt = world.ground_truth().objects["soup_can"]
    assert gt.held and gt.position[2] > can.height / 2 + 0.06
    assert world.status().state is TaskState.SUCCESS  # grasped and lifted 5 cm
    _assert_level(obs)
    obs = world.step(WorldCommand(gripper=GripperCommand.OPEN))
    for _ in range(15):
        obs = world.step(WorldCommand())
    gt = world.ground_truth().objects["soup_can"]
    assert not gt.held and gt.position[2] < can.height / 2 + 0.01  # fell back to the table where released
    assert np.linalg.norm(gt.position[:2] - (grasp[:2] + np.array([-0.05, -0.05]))) < 0.03


def test_world_pushing_a_bottle_over_is_a_failure(world):
    s = _scene("deceptive_grasping")
    obs = world.reset(s, seed=0)
    bottle = s.object("decoy_bottle")  # 0.232 m tall, at (0.613, 0.258)
    # Between the decoys, above the bottle's middle, then sideways into it.
    gap = np.array([bottle.position[0], 0.37, 0.17])
    obs = _drive_to(world, obs, gap - np.array([0.12, 0.0, 0.0]), speed=0.1)
    obs = _drive_to(world, obs, gap, speed=0.1)
    for _ in range(120):
        obs = world.step(WorldCommand(velocity=np.array([0.0, -0.05, 0.0])))
        if world.status().state is not TaskState.RUNNING:
            break
    st = world.status()
    assert st.state is TaskState.FAILURE
    assert st.reason.startswith("tipped: decoy_bottle")


def test_world_a_lapse_at_the_grasp_slides_the_object_along_the_table_upright(world):
    """A simulated person's lapse (docs/simulated-participants.md section 3.3) at its grasp: the open gripper,
    the sports drink between its pads, keeps going forward at 5 cm/s for 2 s. The palm pushes the drink along
    the table, upright (pushed across its grasp height, a squat object slides rather than tips): the attempt
    goes on, and the operator grasps it where it now stands. Not a failure by itself, as in the paper."""
    s = _scene("pick_and_place")
    obs = world.reset(s, seed=0)
    drink = s.object("sports_drink")
    grasp = np.array([drink.position[0], drink.position[1], drink.grasp_height])
    obs = _drive_to(world, obs, grasp - np.array([0.12, 0.0, 0.0]), speed=0.1)
    obs = _drive_to(world, obs, grasp)
    before = world.ground_truth().objects["sports_drink"].position.copy()
    for _ in range(20):
        obs = world.step(WorldCommand(velocity=np.array([0.05, 0.0, 0.0])))
    after = world.ground_truth().objects["sports_drink"]
    assert after.position[0] - before[0] > 0.05  # the palm reached it after 2 cm and pushed it the rest
    assert abs(after.position[1] - before[1]) < 0.01 and after.tilt_deg < 5.0
    assert world.status().state is TaskState.RUNNING


def test_world_out_of_workspace_and_time_limit(world):
    s = _scene("practice_teleop_grasp")
    world.reset(s, seed=0, time_limit_s=0.5)
    for _ in range(4):
        world.step(WorldCommand())
    assert world.status().state is TaskState.RUNNING
    world.step(WorldCommand())
    assert world.status().state is TaskState.FAILURE and "time limit" in world.status().reason
    world.reset(s, seed=0)
    uid = world._bodies["soup_can"].uid
    # Knock it off the table (white-box): it falls below the workspace.
    p.resetBasePositionAndOrientation(uid, [0.44, 0.9, 0.05], [0, 0, 0, 1], physicsClientId=world.client)
    world.step(WorldCommand())
    assert world.status().state is TaskState.FAILURE
    assert world.status().reason.startswith("out of workspace: soup_can")


def test_world_wrist_frame_and_camera_pose(world):
    s = _scene("pick_and_place")
    obs = world.reset(s, seed=3)
    assert obs.frame is None
    obs = world.step(WorldCommand(), want_frame=True)
    f = obs.frame
    assert f.rgb.shape == (240, 320, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (240, 320) and f.depth.dtype == np.float32
    assert f.intrinsics.fx == pytest.approx(307.5)
    fk = gen3.gen3_forward_kinematics(obs.joint_positions, gen3.GEN3_CAMERA_MOUNT)
    assert np.abs(f.base_T_camera - fk).max() < 1e-3
    assert f.base_T_camera[:3, 2] @ np.array([1.0, 0, 0]) > 0.999  # looking forward
    assert f.base_T_camera[:3, 1] @ np.array([0, 0, -1.0]) > 0.999  # image down = down: upright
    valid = f.depth[f.depth > 0]
    assert valid.min() >= DEPTH_MIN_M - 0.01
    # A room, not sky: nearly every pixel has a valid depth, the far ones the front wall's.
    assert (f.depth > 0).mean() > 0.9
    cam_x = f.base_T_camera[0, 3]
    centre = f.depth[100:110, 150:170]  # above the objects: straight ahead to the wall
    assert np.median(centre[centre > 0]) == pytest.approx(ROOM_FRONT_X_M - cam_x, abs=0.1)
    ids = {world._bodies[n].uid for n in ("soup_can", "sports_drink")}
    assert ids <= set(np.unique(f.segmentation).tolist())
    # Noise: two frames of the same still scene differ, and noise grows with distance.
    g = world.step(WorldCommand(), want_frame=True).frame
    both = (f.depth > 0) & (g.depth > 0)
    diff = np.abs(f.depth - g.depth)
    near, far = both & (f.depth < 0.6), both & (f.depth > 1.5)  # the objects; the front wall
    assert 0 < diff[near].mean() < 0.006 and diff[near].mean() < diff[far].mean() < 0.03
    # The fingers are closer than the minimum range: no depth where the segmentation shows the robot.
    robot_px = f.segmentation == world.robot
    assert np.all(f.depth[robot_px] == 0)


def test_world_minimum_range_blanks_close_surfaces(world):
    s = _scene("practice_teleop_grasp")
    obs = world.reset(s, seed=0)
    uid = world._bodies["soup_can"].uid
    far = world.step(WorldCommand(), want_frame=True).frame
    assert np.median(far.depth[far.segmentation == uid]) > DEPTH_MIN_M  # 0.4 m away at the sensing pose
    can = s.object("soup_can").grasp_point(s.table.height)
    obs = _drive_to(world, obs, can - np.array([0.16, 0.0, 0.0]), speed=0.1)
    near = world.step(WorldCommand(), want_frame=True).frame
    # The camera's eye about 0.2 m from the can's front: inside the 0.28 m minimum range, it reads 0.
    assert np.linalg.norm(near.base_T_camera[:3, 3] - can) < DEPTH_MIN_M
    can_px = near.segmentation == uid
    assert can_px.sum() > 100 and np.all(near.depth[can_px] == 0)


def test_world_same_seed_same_trajectory(world):
    s = _scene("deceptive_grasping")

    def run(seed: int) -> tuple[np.ndarray, np.ndarray]:
        obs = world.reset(s, seed=seed)
        op = ScriptedOperator(s)
        xs, depth_sum = [], []
        for i in range(60):
            obs = world.step(op.command(obs), want_frame=(i % 20 == 0))
            xs.append(np.concatenate([obs.ee_position, obs.joint_positions]))
            if obs.frame is not None:
                depth_sum.append(float(obs.frame.depth.sum()))
        return np.array(xs), np.array(depth_sum)

    a, da = run(5)
    b, db = run(5)
    assert np.array_equal(a, b) and np.array_equal(da, db)
    _, dc = run(6)
    assert not np.array_equal(da, dc)  # the seed drives the depth noise


def test_world_30hz_control():
    s = _scene("practice_teleop_grasp")
    with PyBulletWorld(control_rate_hz=30.0, renderer="tiny") as w:
        assert w.dt == pytest.approx(1 / 30)
        obs = w.reset(s, seed=0)
        start = obs.ee_position
        v = np.array([0.0, -0.05, -0.02])
        for _ in range(60):
            obs = w.step(WorldCommand(velocity=v))
        assert obs.time == pytest.approx(2.0)
        moved = (obs.ee_position - start) / obs.time
        assert np.linalg.norm(moved - v) < 0.1 * np.linalg.norm(v)
        assert w.step(WorldCommand(), want_frame=True).frame is not None


def test_world_two_worlds_do_not_interfere(world):
    s = _scene("practice_teleop_grasp")
    a = world.reset(s, seed=0)
    with PyBulletWorld(renderer="tiny") as other:
        other.reset(_scene("shelving"), seed=0)
        for _ in range(10):
            other.step(WorldCommand(velocity=np.array([0.0, 0.05, 0.0])))
        b = world.step(WorldCommand())
    assert np.linalg.norm(b.ee_position - a.ee_position) < 2e-3
    assert world.client != other.client


def test_world_gui_without_display_is_one_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(UserError, match="no display"):
        PyBulletWorld(gui=True)


def test_world_roommate_schedule(world):
    s = _scene("shelving")
    world.reset(s, seed=0)
    gt = world.ground_truth()
    assert not gt.objects["drink_b"].present and gt.objects["drink_a"].present
    assert world.true_object_count() == 1
    while world.time < 20.05:
        world.step(WorldCommand())
    gt = world.ground_truth()
    assert gt.objects["drink_b"].present and gt.objects["crackers"].present
    assert gt.objects["drink_a"].position[:2] == pytest.approx([0.74, 0.43], abs=0.01)  # moved at 3 s
    assert world.true_object_count() == 3
    assert [e for _, e in world.events if e.startswith("roommate")] == [
        "roommate moved drink_a",
        "roommate put crackers on the table",
        "roommate put drink_b on the table",
    ]


def test_world_perception_finds_objects_from_sensing_pose_against_the_room(world):
    pytest.importorskip("vosa.perception")
    from vosa.counting import GeometricCounter
    from vosa.perception import perceive

    for name in available_scenes():
        s = _scene(name)
        world.reset(s, seed=0)
        frame = world.render_wrist()
        intents = perceive(frame, scene_perception_config(s), GeometricCounter())
        assert not intents.frozen, (name, intents.reason)
        present = [st for st in world.ground_truth().objects.values() if st.present]
        assert intents.count == len(present), name
        # From the front the camera sees the objects' front faces: a centroid lies up to about half an
        # object's depth (3.5 cm) short of its centre in x (the authors added +0.025 m to compensate).
        for st in present:
            d = np.linalg.norm(intents.positions[:, :2] - st.position[:2], axis=1)
            assert d.min() < 0.045, (name, st.name, d.min())


@pytest.mark.slow
@pytest.mark.parametrize("name", available_scenes())
def test_world_scripted_controller_completes_task(world, name):
    s = _scene(name)
    obs = world.reset(s, seed=0)
    op = ScriptedOperator(s)
    tilt: dict[str, float | None] = dict.fromkeys(o.name for o in s.objects)
    while world.status().state is TaskState.RUNNING and not op.done:
        obs = world.step(op.command(obs))
        for n, st in world.ground_truth().objects.items():
            if st.present:
                tilt[n] = max(tilt[n] or 0.0, st.tilt_deg)
        if not obs.homing:
            _assert_level(obs)
    for _ in range(5):
        if world.status().state is not TaskState.RUNNING:
            break
        obs = world.step(WorldCommand())
    assert world.status().state is TaskState.SUCCESS, world.status().reason
    # Doable at 5 cm/s well within the time limit.
    assert world.time < 0.6 * s.time_limit_s
    # Grasped level from the front and placed: nothing tipped at any time (decoys, pedestal objects, drinks).
    assert all(t is None or t < 10 for t in tilt.values()), tilt


def test_world_go_home_backs_off_then_moves_the_joints_to_the_reset_angles(world):
    s = _scene("practice_teleop_grasp")
    obs = world.reset(s, seed=0)
    obs = _drive_to(world, obs, [0.55, 0.25, 0.10], speed=0.1)
    start = obs.ee_position
    obs = world.step(WorldCommand(go_home=True))
    assert obs.homing
    path = [obs.ee_position]
    ticks = 0
    while obs.homing and ticks < 200:
        # While homing the commanded velocity is ignored.
        obs = world.step(WorldCommand(velocity=np.array([0.0, -0.05, 0.0])))
        path.append(obs.ee_position)
        if len(path) <= 29:
            _assert_level(obs)  # the back-off holds the orientation
        ticks += 1
    assert not obs.homing
    # The authors' back-off: 3 s toward -x and +z (at 5 cm/s: about 10 cm each way), y unchanged.
    backed = path[29] - start
    assert backed[0] < -0.08 and backed[2] > 0.08 and abs(backed[1]) < 0.01
    # Then the joint move: every joint back on the reset angles, the TCP on the sensing pose, level.
    assert np.abs(obs.joint_positions - gen3.GEN3_SENSING_Q).max() < 0.01
    assert np.linalg.norm(obs.ee_position - s.sensing_pose) < 5e-3
    _assert_level(obs)
    assert ticks * world.dt < 12.0
    assert "homing finished" in [e for _, e in world.events]


def test_world_video_is_written(tmp_path):
    import cv2

    path = tmp_path / "attempt.mp4"
    s = _scene("practice_teleop_grasp")
    with PyBulletWorld(renderer="tiny", video_path=str(path), video_fps=5.0) as w:
        w.reset(s, seed=0)
        for i in range(12):
            w.step(WorldCommand(velocity=np.array([0.0, -0.05, 0.0])), want_frame=(i == 3))
    cap = cv2.VideoCapture(str(path))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, img = cap.read()
    cap.release()
    assert ok and img.shape == (240, 640, 3)
    assert frames >= 5  # 1.2 s at 5 fps
    # A per-attempt file given to reset; the earlier video is closed and kept.
    second = tmp_path / "second.mp4"
    with PyBulletWorld(renderer="tiny", video_path=str(path)) as w:
        w.reset(s, seed=0)
        w.step(WorldCommand())
        w.reset(s, seed=0, video_path=str(second))
        for _ in range(6):
            w.step(WorldCommand())
    assert second.stat().st_size > 1000 and path.stat().st_size > 0


def test_world_realtime_pacing_holds_simulated_time_to_the_wall_clock():
    import time

    paced = PyBulletWorld(control_rate_hz=10.0, realtime=True)
    try:
        paced.reset(_scene("pick_and_place"))
        start = time.monotonic()
        for _ in range(6):
            obs = paced.step(WorldCommand())
        elapsed = time.monotonic() - start
        # 0.6 simulated seconds; the first tick fixes the origin, so at least 5 periods pass on the wall clock.
        assert obs.time == pytest.approx(0.6)
        assert 0.45 <= elapsed < 2.0
    finally:
        paced.close()
