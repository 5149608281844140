"""The operator model against the kinematic double, through the real mapping, policies and trial loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from study.simulated import (
    LET_GO_CONCENTRATION,
    LET_GO_MEAN,
    PARAMETER_DISTRIBUTIONS,
    OperatorParams,
    SimulatedOperator,
    SubGoal,
    draw_params,
    object_positions,
    stable_seed,
)
from study.worlds.base import Observation
from study.worlds.gripper import GEN3_GRIPPER
from study.worlds.kinematic import KinematicScene
from study.worlds.task_judge import GroundTruth, ObjectState
from tests.operator.conftest import goal, run_double
from vosa.joystick import ControlMode, JoystickMapper


def test_stable_seed_is_the_same_across_calls_and_differs_by_part() -> None:
    assert stable_seed(3, "P01") == stable_seed(3, "P01")
    assert stable_seed(3, "P01") != stable_seed(3, "P02")
    assert stable_seed(3, "P01") != stable_seed(4, "P01")


def test_params_same_code_same_person_different_codes_different_people() -> None:
    assert draw_params(7, "P01") == draw_params(7, "P01")
    people = [draw_params(7, f"P{i:02d}") for i in range(1, 41)]
    assert len({p.reaction_time_s for p in people}) == 40
    assert draw_params(7, "P01") != draw_params(8, "P01")
    for p in people:
        assert 0.15 <= p.reaction_time_s <= 0.80
        assert math.radians(3) <= p.direction_noise_rad <= math.radians(30)
        assert 0.0 < p.trust < 1.0 and 0.0 < p.skill < 1.0
        assert p.switch_pause_s > p.reaction_time_s
    # The documented distributions' centres: trust beta(4, 2) has mean 2/3; reaction time median 0.3 s.
    trusts = [draw_params(0, f"S{i}").trust for i in range(400)]
    reactions = [draw_params(0, f"S{i}").reaction_time_s for i in range(400)]
    assert abs(np.mean(trusts) - 2 / 3) < 0.03
    assert abs(np.median(reactions) - 0.30) < 0.02
    assert set(PARAMETER_DISTRIBUTIONS) == {"reaction_time_s", "direction_noise_rad", "trust", "skill",
                                            "switch_pause_s", "let_go_propensity", "tempo", "tolerance_factor",
                                            "keeps_control", "practice_scale"}
    # The let-go propensity: beta with mean LET_GO_MEAN and a + b = LET_GO_CONCENTRATION, drawn last.
    let_go = np.array([draw_params(0, f"S{i}").let_go_propensity for i in range(400)])
    assert np.all((let_go > 0.0) & (let_go < 1.0))
    assert abs(float(np.mean(let_go)) - LET_GO_MEAN) < 0.03
    beta_var = LET_GO_MEAN * (1 - LET_GO_MEAN) / (LET_GO_CONCENTRATION + 1)
    assert abs(float(np.var(let_go)) - beta_var) < 0.3 * beta_var


def test_let_go_propensity_is_drawn_after_every_other_parameter() -> None:
    # The draws before it are those of a generator that stops there: the other parameters did not move.
    p = draw_params(3, "P05")
    rng = np.random.default_rng(stable_seed("operator-params", 3, "P05"))
    reaction = float(np.clip(0.30 * math.exp(0.25 * rng.standard_normal()), 0.15, 0.80))
    assert p.reaction_time_s == reaction
    rng.standard_normal()
    rng.beta(4.0, 2.0)
    rng.beta(5.0, 3.0)
    rng.standard_normal()
    a = LET_GO_MEAN * LET_GO_CONCENTRATION
    assert p.let_go_propensity == float(rng.beta(a, LET_GO_CONCENTRATION - a))


def test_derived_tolerances_shrink_with_skill_and_handover_widens_with_trust() -> None:
    clumsy = OperatorParams(0.3, 0.17, trust=0.2, skill=0.1, switch_pause_s=0.5)
    deft = OperatorParams(0.3, 0.17, trust=0.9, skill=0.9, switch_pause_s=0.5)
    assert deft.tolerance_xy_m < clumsy.tolerance_xy_m
    assert deft.judgement_sd_m < clumsy.judgement_sd_m
    assert deft.handover_cos < clumsy.handover_cos  # a wider cone of accepted headings


def _operator_state_for(direction: np.ndarray, mode: ControlMode) -> np.ndarray:
    """What the real mapper makes of the operator's stick for a wanted base-frame direction."""
    op = SimulatedOperator(OperatorParams(0.3, 1e-9, 0.5, 0.5, 0.5), seed=1, gripper=GEN3_GRIPPER)
    op.stick.noise_angle = 0.0
    state = op.stick.push(direction, mode)
    mapper = JoystickMapper()
    mapper.reset(mode)
    return mapper.map(state).direction


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 1, 0), (-0.6, 0.8, 0), (0.3, -0.4, 0)])
def test_stick_frame_inverts_the_real_xy_mapping(direction: tuple[float, float, float]) -> None:
    want = np.array(direction, dtype=float)
    got = _operator_state_for(want, ControlMode.XY)
    np.testing.assert_allclose(got, want / np.linalg.norm(want), atol=1e-9)


@pytest.mark.parametrize("dz", [1.0, -1.0])
def test_stick_frame_inverts_the_real_z_mapping(dz: float) -> None:
    np.testing.assert_allclose(_operator_state_for(np.array([0.0, 0.0, dz]), ControlMode.Z), [0, 0, dz], atol=1e-9)


def test_object_positions_reads_mappings_and_skips_absent_objects() -> None:
    def state(name: str, position: list[float], present: bool) -> ObjectState:
        return ObjectState(name, "cube", np.array(position, float), np.array([0, 0, 0, 1.0]), 0.0, present, False)

    truth = GroundTruth(0.0, {"a": state("a", [1, 2, 3], True), "b": state("b", [np.nan] * 3, False)}, None)
    positions = object_positions(truth)
    assert set(positions) == {"a"}
    np.testing.assert_array_equal(positions["a"], [1, 2, 3])
    assert set(object_positions({"x": [0, 0, 0]})) == {"x"}
    assert object_positions(None) == {}


def test_it_acts_on_observations_a_reaction_time_old() -> None:
    params = OperatorParams(reaction_time_s=0.5, direction_noise_rad=1e-9, trust=0.0, skill=0.0, switch_pause_s=0.6)
    op = SimulatedOperator(params, seed=1, gripper=GEN3_GRIPPER)
    op.begin_attempt([SubGoal("obj")], "k")
    obj = {"obj": np.array([0.6, 0.3, 0.05])}
    for k in range(10):
        obs = Observation(0.1 * k, np.array([0.4, 0.3, 0.3]), np.array([0, 0, 0, 1.0]), False)
        op.observe(obs, obj)
    assert op.view.delayed(op.clock.now).time == pytest.approx(0.4)


@pytest.mark.parametrize("treatment", ["teleop", "sag"])
@pytest.mark.parametrize("code", ["P01", "P02", "P03"])
def test_completes_pick_and_place_in_the_double(pick_and_place: KinematicScene, treatment: str, code: str) -> None:
    run = run_double(pick_and_place, treatment, code=code)
    assert run.result.outcome == "success", run.result.reason
    if treatment == "teleop":
        # Driving alone it entered every object between the pads (under SAG the robot's own diagonal approach
        # may bring a finger against the can before the operator takes over; the PyBullet tests judge tipping).
        assert run.world is not None and run.world.knocked == set()
    e = run.experience
    assert e.subgoals_done >= 1 and e.subgoals_total == 2
    # Each sub-goal: x-y then z mode (and back), a close and an open through the real trigger mapping.
    assert run.result.mode_switches >= 4
    assert run.result.gripper_actions >= 3
    if treatment == "teleop":
        assert e.assisted_ticks == 0 and e.home_presses >= 1  # no auto-return under Teleop: it pressed Y
    else:
        # SAG's exact oracle aims mostly right (while carrying it may first head for the other pedestal).
        assert e.assisted_ticks > 0 and e.goal_match_fraction > 0.6


def test_same_seed_same_behaviour_and_different_codes_differ(pick_and_place: KinematicScene) -> None:
    a = run_double(pick_and_place, "teleop", code="P04")
    b = run_double(pick_and_place, "teleop", code="P04")
    c = run_double(pick_and_place, "teleop", code="P05")
    assert [s.axes for s in a.states] == [s.axes for s in b.states]
    assert a.result.completion_time_s == b.result.completion_time_s
    assert [s.axes for s in a.states] != [s.axes for s in c.states]
    assert a.result.completion_time_s != c.result.completion_time_s


def test_trusting_participant_lets_the_robot_drive_when_it_heads_right(pick_and_place: KinematicScene) -> None:
    trusting = next(f"P{i:02d}" for i in range(1, 60) if draw_params(1, f"P{i:02d}").trust > 0.8)
    sag = run_double(pick_and_place, "sag", code=trusting)
    teleop = run_double(pick_and_place, "teleop", code=trusting)
    assert sag.result.success and teleop.result.success
    assert sag.experience.handover_ticks > 0 and sag.experience.probe_successes > 0
    assert teleop.experience.handover_ticks == 0 and teleop.experience.probe_successes == 0
    # Probes that worked raised its belief; under Teleop every let-go stopped the arm and lowered it.
    assert sag.experience.belief_end > teleop.experience.belief_end


def test_fights_a_robot_pulling_toward_a_wrong_goal(grasp_behind_decoys: KinematicScene) -> None:
    decoys = np.array([grasp_behind_decoys.objects["decoy_a"], grasp_behind_decoys.objects["decoy_b"]])
    sag = run_double(grasp_behind_decoys, "sag", code="P02", oracle=decoys)
    teleop = run_double(grasp_behind_decoys, "teleop", code="P02")
    assert teleop.result.success
    assert teleop.experience.fight_ticks == 0
    # Lined up in front of the decoys, it passed between them without a finger touching either.
    assert teleop.world is not None and teleop.world.knocked == set()
    assert sag.experience.fight_episodes > 0 and sag.experience.fight_ticks > 0
    assert sag.experience.goal_match_ticks == 0  # SAG never aimed at the target it was not told about


def test_replans_when_the_roommate_moves_its_target() -> None:
    scene = KinematicScene(
        objects={"drink": np.array([0.60, 0.40, 0.06])},
        plan=[goal("drink", np.array([0.50, 0.05, 0.10]), 0.06)],
        roommate=[(2.0, "drink", np.array([0.66, 0.30, 0.06]))],
    )
    run = run_double(scene, "teleop", code="P03")
    assert run.result.success, run.result.reason
    assert run.experience.replans >= 1
    assert np.linalg.norm(run.world.objects["drink"][:2] - [0.50, 0.05]) < 0.02


def test_waits_for_an_object_the_roommate_has_not_brought_yet() -> None:
    scene = KinematicScene(objects={}, plan=[goal("late", half_height_m=0.06)],
                           roommate=[(5.0, "late", np.array([0.5, 0.3, 0.06]))])
    run = run_double(scene, "teleop", code="P01")
    assert run.result.success
    assert run.result.completion_time_s > 5.0
    assert not any(np.any(np.abs(s.axes[:2]) > 0.05) for s in run.states[:40])  # hands off until it appears
