"""Each treatment's behaviour through ``make_policy`` (design 1.5, docs/architecture.md's contract)."""

from __future__ import annotations

import numpy as np
import pytest

from vosa.assistance import AssistanceConfig, AssistanceInput, AssistanceOutput, AssistancePolicy, make_policy
from vosa.camera import CameraIntrinsics, RGBDFrame
from vosa.joystick import GripperAction, HumanCommand
from vosa.perception import PerceptionConfig
from vosa.synthetic import Cylinder, DepthModel, TableScene, look_at, render

HOME = np.array([0.30, 0.35, 0.60])
OBJECTS = np.array([[0.627, 0.314, 0.05], [0.606, 0.488, 0.05]])
PEDESTALS = np.array([[0.57, 0.072, 0.107], [0.816, -0.312, 0.09]])
IDLE = HumanCommand()


def push(direction: tuple[float, float, float], **kw: object) -> HumanCommand:
    d = np.asarray(direction, dtype=float)
    return HumanCommand(direction=d / np.linalg.norm(d), **kw)  # type: ignore[arg-type]


def tick(policy: AssistancePolicy, ee: np.ndarray, human: HumanCommand = IDLE, closed: bool = False,
         homing: bool = False, frame: RGBDFrame | None = None, time: float = 0.0) -> AssistanceOutput:
    return policy.step(AssistanceInput(time, np.asarray(ee, float), closed, homing, human, frame))


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def test_teleop_ignores_goals_and_moves_at_the_speed() -> None:
    p = make_policy("teleop", AssistanceConfig(), oracle_goals=OBJECTS, placement_intents=PEDESTALS)
    assert not p.needs_frames and not p.wants_frame(0.0)
    out = tick(p, HOME, push((0.0, 1.0, 0.0)))
    np.testing.assert_allclose(out.velocity, [0.0, 0.05, 0.0])
    d = out.diagnostics
    assert d.alpha == 0.0 and d.goals.shape == (0, 3) and d.predicted_goal is None and d.predicted_index is None
    np.testing.assert_allclose(d.u, [0.0, 1.0, 0.0])
    # Right next to an object, with the stick released: the arm stays put.
    out = tick(p, OBJECTS[0] + [0.0, 0.0, 0.05])
    assert np.all(out.velocity == 0.0) and out.diagnostics.alpha == 0.0


def test_teleop_returns_home_on_y_only_with_the_gripper_open() -> None:
    p = make_policy("teleop", placement_intents=PEDESTALS)
    tick(p, HOME)
    tick(p, OBJECTS[0], closed=True)
    assert not tick(p, PEDESTALS[0] + [0, 0, 0.1], push((0, 0, 1), home=True), closed=True).go_home
    out = tick(p, PEDESTALS[0] + [0, 0, 0.1])  # released: no automatic return under Teleop
    assert not out.go_home and out.diagnostics.phase == "active_sensing"
    out = tick(p, PEDESTALS[0] + [0, 0, 0.1], HumanCommand(home=True))
    assert out.go_home and np.all(out.velocity == 0.0)


def test_sag_drives_to_its_oracle_goal_when_the_user_lets_go() -> None:
    p = make_policy("sag", AssistanceConfig(), oracle_goals=OBJECTS, placement_intents=PEDESTALS)
    ee = HOME.copy()
    out = tick(p, ee, push(OBJECTS[1] - ee))
    assert out.diagnostics.predicted_index == 1
    assert 0.0 < out.diagnostics.alpha <= 0.8
    for _ in range(400):  # 40 s at 10 Hz, kinematic end effector
        out = tick(p, ee)
        ee = ee + out.velocity * 0.1
    d = out.diagnostics
    assert d.phase == "grasping" and d.predicted_index == 1 and "idle takeover" in d.note
    assert np.linalg.norm(ee - OBJECTS[1]) <= 0.02 + 0.005  # settled inside the stop radius
    assert np.all(out.velocity == 0.0)  # u_r = 0 there: the robot stops on the goal


def test_sag_blends_with_the_alpha_of_the_confidence() -> None:
    p = make_policy("sag", oracle_goals=OBJECTS[:1])
    ee = OBJECTS[0] + [0.0, 0.0, 0.3]
    u_h = np.array([1.0, 0.0, 0.0])
    out = tick(p, ee, HumanCommand(direction=u_h))
    d = out.diagnostics
    c = 0.3 * (u_h @ np.array([0, 0, -1.0])) + 0.7 * np.exp(-0.3)
    assert d.confidence == pytest.approx(c)
    assert d.alpha == pytest.approx(0.8 * (c - 0.4) / 0.3)
    np.testing.assert_allclose(d.u, (1 - d.alpha) * u_h + d.alpha * np.array([0, 0, -1.0]))
    np.testing.assert_allclose(out.velocity, d.u * 0.05)
    np.testing.assert_allclose(d.u_h, u_h)


def test_sag_through_pick_and_place() -> None:
    p = make_policy("sag", AssistanceConfig(), oracle_goals=OBJECTS, placement_intents=PEDESTALS)
    tick(p, HOME)
    tick(p, OBJECTS[0], push((0, 0, -1)))
    out = tick(p, OBJECTS[0], HumanCommand(gripper=GripperAction.CLOSE))
    assert out.gripper is GripperAction.CLOSE
    out = tick(p, OBJECTS[0], closed=True)  # the world has closed the gripper
    d = out.diagnostics
    assert d.phase == "placing" and d.goal_kind == "placements"
    np.testing.assert_allclose(d.goals, PEDESTALS)
    assert np.all(d.u_h_memory == 0.0)  # reset at the grasp
    out = tick(p, OBJECTS[0] + [0, 0, 0.1], push(PEDESTALS[0] - OBJECTS[0]), closed=True)
    assert out.diagnostics.predicted_index == 0
    out = tick(p, PEDESTALS[0] + [0.01, 0.0, 0.1])  # released over pedestal 0
    assert out.go_home and np.all(out.velocity == 0.0) and out.diagnostics.placement_used == (True, False)
    out = tick(p, HOME + 0.1, homing=True)
    assert not out.go_home and "homing" in out.diagnostics.note and np.all(out.velocity == 0.0)
    out = tick(p, HOME)
    assert out.diagnostics.phase == "object_sensing"
    np.testing.assert_allclose(out.diagnostics.goals, OBJECTS)
    tick(p, OBJECTS[1], closed=True)
    out = tick(p, OBJECTS[1] + [0, 0, 0.1], closed=True)
    np.testing.assert_allclose(out.diagnostics.goals, PEDESTALS[1:])
    assert out.diagnostics.predicted_index == 0


def test_placement_height_rule() -> None:
    p = make_policy("sag", AssistanceConfig(grasp_placement_lift_m=0.08), oracle_goals=OBJECTS,
                    placement_intents=PEDESTALS)
    tick(p, HOME)
    tick(p, OBJECTS[0], closed=True)
    out = tick(p, OBJECTS[0], closed=True)
    np.testing.assert_allclose(out.diagnostics.goals[:, 2], [0.13, 0.13])


def test_deceptive_grasping_stops_assisting_at_the_grasp() -> None:
    p = make_policy("sag", oracle_goals=OBJECTS, has_placing=False)
    tick(p, HOME)
    out = tick(p, OBJECTS[0], closed=True)
    assert out.diagnostics.phase == "done" and out.diagnostics.goals.shape == (0, 3)
    out = tick(p, OBJECTS[0], push((0, 0, 1)), closed=True)
    np.testing.assert_allclose(out.velocity, [0, 0, 0.05])
    assert not out.go_home


def test_sag_without_an_oracle_is_teleop_like() -> None:
    p = make_policy("sag", oracle_goals=None)
    out = tick(p, HOME, push((1, 0, 0)))
    np.testing.assert_allclose(out.velocity, [0.05, 0, 0])
    assert out.diagnostics.note == "no goals"


def test_make_policy_errors() -> None:
    with pytest.raises(ValueError, match="unknown treatment 'shared'; expected one of: teleop, sag, vosa"):
        make_policy("shared")
    with pytest.raises(ValueError, match=r"oracle_goals must be a finite \(K, 3\) array"):
        make_policy("sag", oracle_goals=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="unknown alpha function 'step'"):
        AssistanceConfig(alpha_function="step")
    with pytest.raises(ValueError, match="speed_m_s must be a positive number"):
        AssistanceConfig(speed_m_s=0.0)


# --- VOSA, on frames rendered by vosa.synthetic -------------------------------------------------------------

SCENE = TableScene(objects=(Cylinder((0.62, 0.30), 0.035, 0.12), Cylinder((0.62, 0.48), 0.035, 0.12)))
K = CameraIntrinsics.d435i_color(320, 240)
SENSING_CAMERA = look_at(HOME, (0.65, 0.38, 0.0))


def frame_at(camera_position: np.ndarray, time: float = 0.0) -> RGBDFrame:
    pose = SENSING_CAMERA.copy()
    pose[:3, 3] = camera_position
    return render(SCENE, K, pose, depth_model=DepthModel.ideal(), time=time)


def vosa() -> AssistancePolicy:
    return make_policy("vosa", AssistanceConfig(), placement_intents=PEDESTALS, perception=PerceptionConfig())


def test_vosa_has_no_goals_until_it_sees_and_then_drives_to_what_it_saw() -> None:
    p = vosa()
    assert p.needs_frames and p.wants_frame(0.0)
    out = tick(p, HOME, push((1, 0, 0)))
    assert out.diagnostics.goals.shape == (0, 3) and out.diagnostics.intent_set is None
    out = tick(p, HOME, push((1, 0, 0)), frame=frame_at(HOME, 0.1), time=0.1)
    d = out.diagnostics
    assert d.intents_changed and d.intent_set is not None and d.intent_set.count == 2
    assert d.goals.shape == (2, 3)
    # The perceived centroids lie on the two cylinders (visible surface: within a few cm of their axes).
    np.testing.assert_allclose(d.goals[:, :2], [[0.62, 0.30], [0.62, 0.48]], atol=0.03)
    assert not p.wants_frame(0.3) and p.wants_frame(0.6)  # 2 Hz
    ee = HOME.copy()
    tick(p, ee, push(d.goals[1] - ee), time=0.2)
    out = tick(p, ee, time=0.3)
    np.testing.assert_allclose(out.velocity, 0.05 * unit(d.goals[1] - ee))


def test_vosa_keeps_its_intents_when_the_camera_is_too_close() -> None:
    p = vosa()
    first = tick(p, HOME, push((1, 0, 0)), frame=frame_at(HOME)).diagnostics
    same = tick(p, HOME, push((1, 0, 0)), frame=frame_at(HOME, 0.5), time=0.5).diagnostics
    assert not same.intents_changed  # the same view gives the same set
    near = np.array([0.60, 0.39, 0.12])
    d = tick(p, near, push((0, 0, -1)), frame=frame_at(near, 1.0), time=1.0).diagnostics
    assert d.intent_set is not None and d.intent_set.frozen and d.note.startswith("intents frozen")
    assert not d.intents_changed
    np.testing.assert_array_equal(d.goals, first.goals)


def test_vosa_ignores_frames_while_placing_and_uses_the_known_placements() -> None:
    p = vosa()
    tick(p, HOME, frame=frame_at(HOME))
    tick(p, np.array([0.62, 0.30, 0.06]), closed=True)
    d = tick(p, np.array([0.62, 0.30, 0.16]), closed=True, frame=frame_at(HOME)).diagnostics
    assert d.phase == "placing" and not d.intents_changed and not p.wants_frame(10.0)
    np.testing.assert_allclose(d.goals, PEDESTALS)


def test_idle_takeover_from_proximity_alone_unless_input_is_required() -> None:
    near = OBJECTS[0] + [0.0, 0.0, 0.3]  # c = 0.7 exp(-0.3) = 0.52 with no input ever given
    authors = make_policy("sag", oracle_goals=OBJECTS[:1])
    out = tick(authors, near)
    assert out.diagnostics.takeover and out.diagnostics.alpha == 1.0
    np.testing.assert_allclose(out.velocity, [0, 0, -0.05])
    guarded = make_policy("sag", AssistanceConfig(takeover_needs_input=True), oracle_goals=OBJECTS[:1])
    out = tick(guarded, near)
    assert not out.diagnostics.takeover and np.all(out.velocity == 0.0)
    tick(guarded, near, push((0.0, 0.0, -1.0)))
    out = tick(guarded, near)  # handed over by letting go
    assert out.diagnostics.takeover
    np.testing.assert_allclose(out.velocity, [0, 0, -0.05])


def test_vosa_holds_its_intents_outside_the_sensing_radius() -> None:
    p = make_policy("vosa", AssistanceConfig(sensing_radius_m=0.15), perception=PerceptionConfig())
    first = tick(p, HOME, frame=frame_at(HOME)).diagnostics
    assert first.intents_changed and len(first.goals) == 2
    away = HOME + np.array([0.2, 0.0, -0.1])  # 0.22 m from the sensing pose
    assert p.wants_frame(1.0) and not p.wants_frame(1.0, away) and p.wants_frame(1.0, HOME + 0.05)
    d = tick(p, away, push((1, 0, 0)), frame=frame_at(away, 1.0), time=1.0).diagnostics
    assert d.note.startswith("intents held: end effector 0.22 m from the sensing pose")
    assert d.intent_set is first.intent_set and not d.intents_changed
    np.testing.assert_array_equal(d.goals, first.goals)
    with pytest.raises(ValueError, match="sensing_radius_m must be a positive number"):
        AssistanceConfig(sensing_radius_m=0.0)
