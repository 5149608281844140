"""The world's simulation settings (study.worlds.sim_settings): the presets, and each FAST setting against FULL.

FULL (the default) is the world of c397e18; FAST moves the arm kinematically in quiet ticks, renders the
perception frames without a segmentation mask and solves the resolved rate with one SVD. The grasp, tip and
placement tests of test_world_sim.py run with FAST; here each setting is held against FULL, and the quiet
ticks' cheap bookkeeping (the clearance bound, the cached link frames) against the exact check it stands for.
"""

from __future__ import annotations

import copy
import os
from dataclasses import replace

import numpy as np
import pytest

from study.errors import UserError
from study.scenes import load_scene, scene_path
from study.worlds.base import GripperCommand, Observation, TaskState, WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_arm import ArmController
from study.worlds.sim_quiet import KinematicTicks
from study.worlds.sim_render import p
from study.worlds.sim_settings import FAST, FULL, SETTINGS_ENV, default_settings, preset

pytestmark = pytest.mark.slow


def _scene(name: str):
    return load_scene(scene_path(name))


def _drive(world: PyBulletWorld, obs: Observation, goal, speed: float = 0.05, max_ticks: int = 400) -> Observation:
    goal = np.asarray(goal, float)
    for _ in range(max_ticks):
        d = goal - obs.ee_position
        dist = float(np.linalg.norm(d))
        if dist < 0.002:
            return obs
        obs = world.step(WorldCommand(velocity=d / dist * min(speed, 2.0 * dist)))
    raise AssertionError(f"did not reach {goal}: at {obs.ee_position}")


# A free-space path from the sensing pose of pick_and_place: up, forward, left, down and back (m/s, ticks).
FREE_PATH = [((0.0, 0.0, 0.05), 20), ((0.05, 0.0, 0.0), 30), ((0.0, 0.05, 0.0), 20), ((0.0, -0.03, -0.04), 15),
             ((-0.05, 0.0, 0.0), 20), ((0.0, 0.0, 0.0), 10)]


def _free_path_positions(settings) -> tuple[np.ndarray, PyBulletWorld]:
    world = PyBulletWorld(renderer="tiny", settings=settings)
    obs = world.reset(_scene("pick_and_place"), seed=0)
    out = [obs.ee_position]
    for v, ticks in FREE_PATH:
        for _ in range(ticks):
            obs = world.step(WorldCommand(velocity=np.array(v)))
            out.append(obs.ee_position)
    return np.array(out), world


def test_world_settings_presets_and_the_environment(monkeypatch):
    # FULL is the world of c397e18: 240 Hz, 10 solver iterations (50 holding), every tick stepped.
    assert (FULL.physics_hz, FULL.solver_iterations, FULL.held_solver_iterations) == (240.0, 10, 50)
    assert not FULL.kinematic_free_space and FULL.wrist_segmentation and not FULL.one_svd_solve
    assert FAST.kinematic_free_space and not FAST.wrist_segmentation and FAST.one_svd_solve
    assert FULL.wrist_shadows and not FAST.wrist_shadows
    assert (FULL.contact_margin_m, FAST.contact_margin_m) == (0.01, 0.002)
    assert (FAST.physics_hz, FAST.solver_iterations, FAST.held_solver_iterations) == (240.0, 10, 50)
    assert preset("full") is FULL and preset("fast") is FAST
    with pytest.raises(UserError, match="no preset 'quick'; expected one of fast, full"):
        preset("quick")
    monkeypatch.delenv(SETTINGS_ENV, raising=False)
    assert default_settings() is FULL
    monkeypatch.setenv(SETTINGS_ENV, "fast")
    assert default_settings() is FAST
    with PyBulletWorld(renderer="tiny") as world:
        assert world.settings is FAST
    monkeypatch.setenv(SETTINGS_ENV, "slow")
    with pytest.raises(UserError, match=f"the environment's {SETTINGS_ENV}: no preset 'slow'"):
        PyBulletWorld(renderer="tiny")
    with pytest.raises(ValueError, match="rest_ticks"):
        replace(FAST, rest_ticks=0)


def test_world_quiet_free_space_follows_the_full_trajectory_within_5_mm():
    full, w_full = _free_path_positions(FULL)
    fast, w_fast = _free_path_positions(FAST)
    try:
        # Nothing touches anything on this path: almost every tick is quiet (the first ones wait for the
        # objects to be at rest), and the full world stepped all of them.
        assert w_full.quiet_ticks == 0 and w_full.dynamic_ticks == len(full) - 1
        assert w_fast.quiet_ticks >= 0.9 * (len(fast) - 1)
        # The kinematic arm has no motor sag, the dynamic one makes up for it by feedback: the same path.
        assert np.max(np.linalg.norm(fast - full, axis=1)) < 0.005
        assert np.linalg.norm(fast[-1] - full[-1]) < 0.003
        # The objects stayed where they were.
        for name, st in w_fast.ground_truth().objects.items():
            assert np.linalg.norm(st.position - w_full.ground_truth().objects[name].position) < 1e-3, name
    finally:
        w_full.close()
        w_fast.close()


def test_world_a_tick_that_is_not_quiet_leaves_no_trace():
    # FAST's quiet ticks alone (the SVD and the segmentation as in FULL), with a clearance no posture has: every
    # tick is moved kinematically, found not clear, put back and stepped: bit for bit FULL's trajectory.
    never = replace(FAST, name="never clear", one_svd_solve=False, wrist_segmentation=True, contact_margin_m=5.0)
    full, w_full = _free_path_positions(FULL)
    tried, w_tried = _free_path_positions(never)
    try:
        assert w_tried.quiet_ticks == 0
        np.testing.assert_array_equal(tried, full)
        np.testing.assert_array_equal(w_tried.arm.joint_positions(), w_full.arm.joint_positions())
    finally:
        w_full.close()
        w_tried.close()


def _carry_and_lower(settings) -> tuple[PyBulletWorld, dict[str, float | np.ndarray]]:
    """Grasp the can, carry it up and aside, then push it 2 cm further down than the table lets it go and
    release it: the world (open) and what was seen on the way."""
    scene = _scene("practice_teleop_grasp")
    can = scene.object("soup_can")
    world = PyBulletWorld(renderer="tiny", settings=settings)
    seen: dict[str, float | np.ndarray] = {}
    obs = world.reset(scene, seed=0)
    grasp = can.grasp_point(scene.table.height)
    obs = _drive(world, obs, grasp - np.array([0.10, 0.0, 0.0]), speed=0.1)
    obs = _drive(world, obs, grasp, speed=0.05)
    obs = world.step(WorldCommand(gripper=GripperCommand.CLOSE))
    assert world.held_object == "soup_can"
    offset = world.ground_truth().objects["soup_can"].position - obs.ee_position
    quiet = world.quiet_ticks
    obs = _drive(world, obs, grasp + np.array([-0.05, 0.10, 0.15]), speed=0.05)
    st = world.ground_truth().objects["soup_can"]
    seen["carried_quiet"] = world.quiet_ticks - quiet
    seen["carry_offset_error"] = float(np.linalg.norm(st.position - obs.ee_position - offset))
    seen["carry_tilt"] = st.tilt_deg
    dynamic = world.dynamic_ticks
    target = grasp + np.array([-0.05, 0.10, -0.02])
    for _ in range(60):
        d = target - obs.ee_position
        obs = world.step(WorldCommand(velocity=0.05 * d / max(float(np.linalg.norm(d)), 0.05)))
    seen["lowered_dynamic"] = world.dynamic_ticks - dynamic
    seen["tcp"] = obs.ee_position
    seen["can_bottom"] = world.ground_truth().objects["soup_can"].position[2] - can.height / 2 - scene.table.height
    obs = world.step(WorldCommand(gripper=GripperCommand.OPEN))
    for _ in range(15):
        obs = world.step(WorldCommand(velocity=np.array([-0.05, 0.0, 0.0])))
    seen["placed"] = world.ground_truth().objects["soup_can"].position
    return world, seen


def test_world_held_object_is_carried_where_the_grasp_holds_it_and_placed_by_the_physics():
    w_full, full = _carry_and_lower(FULL)
    w_fast, fast = _carry_and_lower(FAST)
    try:
        # Carried through the air kinematically, where the grasp constraint holds it (within a millimetre).
        assert fast["carried_quiet"] > 20 and full["carried_quiet"] == 0
        assert fast["carry_offset_error"] < 1e-3 and fast["carry_tilt"] < 1.0
        # Near the table the physics runs again: the fingers and the can stop on the table as in FULL (the TCP
        # short of the target, the can not pushed into the table), and it is placed where FULL places it.
        # (Half of the 60 lowering ticks, from where the can comes within the 2 mm margin of the table.)
        assert fast["lowered_dynamic"] >= 25
        assert np.linalg.norm(fast["tcp"] - full["tcp"]) < 0.002
        assert fast["can_bottom"] > -0.002 and abs(fast["can_bottom"] - full["can_bottom"]) < 0.002
        assert np.linalg.norm(fast["placed"] - full["placed"]) < 0.003
        st = w_fast.ground_truth().objects["soup_can"]
        assert not st.held and st.tilt_deg < 5 and w_fast.status().state is not TaskState.FAILURE
    finally:
        w_full.close()
        w_fast.close()


def test_world_an_object_moved_by_something_else_is_stepped_until_it_rests_again():
    scene = _scene("practice_teleop_grasp")
    with PyBulletWorld(renderer="tiny", settings=FAST) as world:
        world.reset(scene, seed=0)
        # After reset the objects have not yet ended rest_ticks dynamic ticks at rest: those are stepped.
        for _ in range(FAST.rest_ticks):
            world.step(WorldCommand())
        assert world.quiet_ticks == 0 and world.dynamic_ticks == FAST.rest_ticks
        world.step(WorldCommand())
        assert world.quiet_ticks == 1
        # The can dropped from 5 cm (white-box, as the roommate moves objects): it falls, it is not frozen.
        uid = world._bodies["soup_can"].uid
        pos = np.array(p.getBasePositionAndOrientation(uid, physicsClientId=world.client)[0])
        raised = (pos + np.array([0.0, 0.0, 0.05])).tolist()
        p.resetBasePositionAndOrientation(uid, raised, [0, 0, 0, 1], physicsClientId=world.client)
        assert world._kinematic is not None
        world._kinematic.disturbed(uid)
        dynamic = world.dynamic_ticks
        for _ in range(10):
            world.step(WorldCommand())
        assert world.dynamic_ticks - dynamic >= 3
        z = world.ground_truth().objects["soup_can"].position[2]
        assert abs(z - pos[2]) < 0.002  # back on the table


def test_world_perception_frames_carry_segmentation_only_when_the_settings_say():
    scene = _scene("practice_teleop_grasp")
    for settings, has_mask in ((FULL, True), (FAST, False)):
        with PyBulletWorld(renderer="tiny", settings=settings) as world:
            world.reset(scene, seed=0)
            frame = world.step(WorldCommand(), want_frame=True).frame
            assert frame is not None and (frame.segmentation is not None) is has_mask
            assert np.count_nonzero(frame.depth) > 0.5 * frame.depth.size
            assert world.render_wrist().segmentation is not None  # a direct render has it in both


def _egl_world(settings) -> PyBulletWorld:
    world = PyBulletWorld(renderer="auto", settings=settings)
    if world.renderer_name != "egl":
        world.close()
        pytest.skip("the EGL renderer plugin does not load here")
    return world


def test_world_fast_perception_frames_skip_the_egl_shadow_pass_and_nothing_else():
    scene = _scene("pick_and_place")
    full, fast = _egl_world(FULL), _egl_world(FAST)
    try:
        full.reset(scene, seed=0)
        fast.reset(scene, seed=0)
        a = full.step(WorldCommand(), want_frame=True).frame
        b = fast.step(WorldCommand(), want_frame=True).frame
        assert a is not None and b is not None
        # The same view: the same geometry (depth, its noise drawn alike), only the shading differs, and only
        # where the shadow pass put a cast shadow or a highlight.
        assert np.array_equal(a.base_T_camera, b.base_T_camera)
        assert np.mean(np.abs(a.depth - b.depth) < 1e-3) > 0.999
        shading = np.abs(a.rgb.astype(int) - b.rgb.astype(int)).sum(axis=2)
        assert 0.01 < np.mean(shading > 0) < 0.9
        # Interleaved worlds of one process each draw theirs: the plugin's flag is off for FAST's renders alone.
        # A view with the shadow pass depends a little on what the renderer drew before it (tens of pixels, in
        # FULL as before this setting; why, in the plugin, is not known here); a view without the pass does not.
        def close_to(x: np.ndarray, y: np.ndarray) -> bool:
            return float(np.mean((x != y).any(axis=2))) < 0.002

        assert close_to(full.render_wrist(segmentation=False).rgb, a.rgb)
        assert np.array_equal(fast.render_wrist(segmentation=False, shadows=False).rgb, b.rgb)
        assert close_to(full.render_wrist(segmentation=False).rgb, a.rgb)
        assert np.array_equal(fast.render_wrist(segmentation=False, shadows=False).rgb, b.rgb)
        # FAST's other views (the video, the participant's window) keep the shadow pass.
        assert close_to(fast.render_wrist(segmentation=False).rgb, a.rgb)
        overview, pose, intr = fast.render_overview()
        flat = fast._render(pose, intr, near=0.1, far=4.0, segmentation=False, shadows=False).rgb
        assert np.mean((overview != flat).any(axis=2)) > 0.01
        assert close_to(fast.render_overview()[0], overview)
        assert fast._shadow_pass is not None and fast._shadow_pass.on  # left as the plugin has it
    finally:
        full.close()
        fast.close()
    with pytest.raises(RuntimeError, match="closed"):  # the plugin may be gone with its client: no write
        fast._render(pose, intr, shadows=False)


def test_world_fast_refuses_an_egl_renderer_whose_shadow_pass_it_cannot_switch(monkeypatch):
    import study.worlds.sim_render as sim_render

    monkeypatch.setattr(sim_render, "egl_shadow_pass", lambda: None)
    world = PyBulletWorld(renderer="auto", settings=FULL)  # FULL keeps the pass: nothing to switch
    egl = world.renderer_name == "egl"
    world.close()
    if not egl:
        pytest.skip("the EGL renderer plugin does not load here")
    with pytest.raises(UserError, match="simulation settings 'fast': this pybullet's EGL renderer has no "
                                        r"shadow-pass flag .* use the full preset"):
        PyBulletWorld(renderer="auto", settings=FAST)
    with PyBulletWorld(renderer="tiny", settings=FAST) as world:  # the TinyRenderer draws no shadows anyway
        assert world.renderer_name == "tiny"


def test_world_fast_gives_llvmpipe_one_thread_unless_the_environment_says_otherwise(monkeypatch):
    from study.worlds.sim_render import LLVMPIPE_THREADS_ENV

    assert FAST.render_threads == 1 and FULL.render_threads is None
    with pytest.raises(ValueError, match="render_threads"):
        replace(FAST, render_threads=0)
    monkeypatch.delenv(LLVMPIPE_THREADS_ENV, raising=False)
    PyBulletWorld(renderer="auto", settings=FULL).close()
    assert LLVMPIPE_THREADS_ENV not in os.environ  # FULL leaves Mesa its default
    PyBulletWorld(renderer="tiny", settings=FAST).close()
    assert LLVMPIPE_THREADS_ENV not in os.environ  # no EGL, no llvmpipe to tell
    PyBulletWorld(renderer="auto", settings=FAST).close()
    assert os.environ[LLVMPIPE_THREADS_ENV] == "1"
    monkeypatch.setenv(LLVMPIPE_THREADS_ENV, "3")
    PyBulletWorld(renderer="auto", settings=FAST).close()
    assert os.environ[LLVMPIPE_THREADS_ENV] == "3"  # a lab's own choice is kept


def test_world_elf_symbol_reads_the_full_symbol_table(tmp_path):
    import importlib.util

    from study.worlds.sim_render import EGL_SHADOW_FLAG, _elf_symbol

    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or spec.origin is None:
        pytest.skip("no EGL renderer plugin here")
    found = _elf_symbol(spec.origin, EGL_SHADOW_FLAG)
    assert found is not None and found[1] == 1 and found[0] > 0  # a file-local bool in its data
    assert _elf_symbol(spec.origin, b"noSuchSymbolAnywhere") is None
    (tmp_path / "not-elf.so").write_bytes(b"#!/bin/sh\n")
    assert _elf_symbol(str(tmp_path / "not-elf.so"), EGL_SHADOW_FLAG) is None


def test_world_one_svd_solve_equals_the_inverse_and_pseudo_inverse():
    rng = np.random.default_rng(3)
    arm = ArmController.__new__(ArmController)
    arm.dt, arm.q_rest = 0.1, rng.normal(size=7)
    arm.limits = np.full(7, -10.0), np.full(7, 10.0)
    for i in range(50):
        jac = rng.normal(size=(6, 7))
        if i % 5 == 0:  # nearly singular: a row almost repeated (the pseudo-inverse drops that direction)
            jac[5] = jac[4] * (1.0 + 1e-6)
        twist, q = rng.normal(size=6), rng.normal(size=7)
        arm.one_svd = False
        reference, _ = arm._solve(jac, twist, q)
        arm.one_svd = True
        one, _ = arm._solve(jac, twist, q)
        np.testing.assert_allclose(one, reference, atol=1e-9)


def test_world_the_clearance_bound_declares_quiet_only_what_the_exact_check_would(monkeypatch):
    # Every tick the bound (or a measuring query) declares clear is checked again exactly, at the same posture:
    # a grasp approached to the can, carried up and lowered onto the table (contact), then released.
    decided = {"bound": 0, "checked": 0}
    original = KinematicTicks._quiet_clearance

    def checked(self, motion, moved, free, held, start, end):
        bound = self.clearance
        by_bound = bound is not None and bound.key == start
        by_bound = by_bound and not copy.deepcopy(bound).advance(motion, moved, self.settings.contact_margin_m).any()
        clear = original(self, motion, moved, free, held, start, end)
        if clear:
            assert self._clear(self.settings.contact_margin_m + moved, free, held), "passed what the check fails"
            decided["checked"] += 1
            decided["bound"] += by_bound
        return clear

    monkeypatch.setattr(KinematicTicks, "_quiet_clearance", checked)
    scene = _scene("practice_teleop_grasp")
    grasp = scene.object("soup_can").grasp_point(scene.table.height)
    with PyBulletWorld(renderer="tiny", settings=FAST) as world:
        obs = world.reset(scene, seed=0)
        obs = _drive(world, obs, grasp - np.array([0.10, 0.0, 0.0]), speed=0.1)
        obs = _drive(world, obs, grasp, speed=0.05)
        obs = world.step(WorldCommand(gripper=GripperCommand.CLOSE))
        assert world.held_object == "soup_can"
        obs = _drive(world, obs, grasp + np.array([-0.05, 0.10, 0.15]))
        for _ in range(40):
            obs = world.step(WorldCommand(velocity=np.array([0.0, 0.0, -0.05])))
        world.step(WorldCommand(gripper=GripperCommand.OPEN))
        for _ in range(15):
            world.step(WorldCommand(velocity=np.array([-0.05, 0.0, 0.0])))
        assert decided["checked"] == world.quiet_ticks and world.dynamic_ticks > 15
    # Most quiet ticks were passed by the bound alone (the test is not vacuous).
    assert decided["bound"] > 0.5 * decided["checked"] > 20


def _quiet_run(world: PyBulletWorld) -> Observation:
    obs = world.reset(_scene("practice_teleop_grasp"), seed=0)
    for _ in range(8):
        obs = world.step(WorldCommand(velocity=np.array([0.0, 0.0, 0.03])))
    assert world._kinematic is not None and world._kinematic.clearance is not None
    return obs


def test_world_an_object_moved_into_the_arm_ends_the_bound_even_unannounced():
    with PyBulletWorld(renderer="tiny", settings=FAST) as world:
        _quiet_run(world)
        kinematic = world._kinematic
        assert kinematic is not None
        # The can put in the gripper's way (white-box), without telling the quiet ticks (no disturbed()): its new
        # pose is not the one the bound was measured with, so the clearance is measured again, and fails.
        uid = world._bodies["soup_can"].uid
        finger = p.getLinkState(world.robot, world._fingers[0], physicsClientId=world.client)[0]
        p.resetBasePositionAndOrientation(uid, finger, [0, 0, 0, 1], physicsClientId=world.client)  # into a finger
        dynamic = world.dynamic_ticks
        world.step(WorldCommand(velocity=np.array([0.0, 0.0, 0.03])))
        assert world.dynamic_ticks == dynamic + 1 and kinematic.clearance is None
        # Announced (the roommate's way), the bound is dropped at once.
        _quiet_run(world)
        kinematic = world._kinematic
        assert kinematic is not None and kinematic.clearance is not None
        kinematic.disturbed(world._bodies["soup_can"].uid)
        assert kinematic.clearance is None


def test_world_cached_link_frames_stand_in_only_while_the_joints_are_where_the_last_quiet_tick_left_them():
    # Two worlds on one path; the arm's first joint is turned aside (white-box) between two quiet ticks. The
    # tick after must measure its motion from where the arm is (a few millimetres: quiet), not from the cached
    # frames (30 cm: not clear of the table): bit for bit what a world does with its cache emptied by hand.
    runs = []
    for forget in (False, True):
        with PyBulletWorld(renderer="tiny", settings=FAST) as world:
            _quiet_run(world)
            kinematic = world._kinematic
            assert kinematic is not None and kinematic._last is not None
            q = p.getJointState(world.robot, world._arm[0], physicsClientId=world.client)[0]
            p.resetJointState(world.robot, world._arm[0], q + 0.3, physicsClientId=world.client)
            if forget:
                kinematic._last = None
                kinematic.clearance = None
            quiet = world.quiet_ticks
            path = [world.step(WorldCommand(velocity=np.array([0.0, 0.0, 0.03]))) for _ in range(10)]
            assert world.quiet_ticks == quiet + 10
            runs.append(np.array([np.concatenate([o.ee_position, o.joint_positions]) for o in path]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_world_a_quiet_ticks_observation_is_the_physics_read_back_bit_for_bit():
    # After a quiet tick the observation takes the TCP pose and the joints from the tick (not read again):
    # they must be what the physics reports, also while an object is carried.
    scene = _scene("practice_teleop_grasp")
    grasp = scene.object("soup_can").grasp_point(scene.table.height)
    with PyBulletWorld(renderer="tiny", settings=FAST) as world:
        obs = _drive(world, world.reset(scene, seed=0), grasp, speed=0.1)
        world.step(WorldCommand(gripper=GripperCommand.CLOSE))
        assert world.held_object == "soup_can"
        compared = 0
        for _ in range(20):
            quiet = world.quiet_ticks
            obs = world.step(WorldCommand(velocity=np.array([-0.02, 0.02, 0.04])))
            compared += world.quiet_ticks - quiet
            x, quat = world.arm.tcp_pose()
            np.testing.assert_array_equal(obs.ee_position, x)
            np.testing.assert_array_equal(obs.ee_orientation, quat)
            np.testing.assert_array_equal(obs.joint_positions, world.arm.joint_positions())
        assert compared > 10


def test_world_an_objects_state_is_kept_while_it_stands_still_and_renewed_when_anything_moves_it():
    with PyBulletWorld(renderer="tiny", settings=FAST) as world:
        _quiet_run(world)
        first = world.ground_truth().objects["soup_can"]
        world.step(WorldCommand(velocity=np.array([0.0, 0.0, 0.03])))
        kept = world.ground_truth().objects["soup_can"]
        assert kept is first and not kept.position.flags.writeable and not kept.orientation.flags.writeable
        # Moved by something other than the physics (white-box, unannounced): a new state, where it now is, and the
        # judge decides on it (out of the workspace) rather than on the remembered one.
        uid = world._bodies["soup_can"].uid
        p.resetBasePositionAndOrientation(uid, [3.0, 0.0, 0.5], [0, 0, 0, 1], physicsClientId=world.client)
        world.step(WorldCommand())
        moved = world.ground_truth().objects["soup_can"]
        assert moved is not first
        np.testing.assert_array_equal(moved.position, [3.0, 0.0, 0.5])
        assert world.status().reason.startswith("out of workspace: soup_can")
