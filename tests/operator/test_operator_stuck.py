"""How the simulated participant gets out of trouble (docs/simulated-participants.md section 3.2): it notices that
nothing progresses and pushes through, and, hands off, it takes the stick when the arm drives for another object.
Each mechanism is a population field, 0 (off) by default: off, the operator does what it did before them. And
one rule everyone has (section 3): having lost its line-up in front of its object LINE_UP_TRIES times, it stops
steering its corrections around the objects it saw the robot drawn to."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from study.errors import ConfigError
from study.simulated import OperatorParams, SimulatedOperator, SubGoal, draw_params, grasp, recovery
from study.simulated.population import RECOVERY_FIELDS, Population
from study.simulated.stages import finish_subgoal
from study.trial import AttemptResult
from study.worlds.gripper import GEN3_GRIPPER
from study.worlds.sim_settings import SimSettings
from tests.support.operator_views import can_operator, see
from vosa.joystick import ControlMode

REPO = Path(__file__).resolve().parents[2]
TICK_S = 0.1
# Trust 0: no let-go probes (their rate is proportional to the belief), so every tick is the stick's own choice.
STILL = OperatorParams(0.3, 1e-9, trust=0.0, skill=0.5, switch_pause_s=0.5)


def _pushes_against_a_stuck_arm(patience_s: float, remaining: list[float]) -> list[bool]:
    """Each tick, it wants to go 1 cm forward (``remaining[i]`` m still to go) while the arm stays where it is
    (an assistance that holds it there): whether its stick was deflected that tick (the operator's own rule:
    a neutral stick while it looks after a tap)."""
    op = can_operator(dataclasses.replace(STILL, stall_patience_s=patience_s))
    ee = np.array([0.5, 0.0, 0.1])
    pushed = []
    for i, left in enumerate(remaining):
        t = i * TICK_S
        snap = see(op, t, ee, {})
        if t < op.stick.hold_until:
            pushed.append(False)
            op.stick.neutral()
            continue
        ahead = ee + np.array([left, 0.0, 0.0])
        state = op.trust.move(np.array([1.0, 0.0, 0.0]), ControlMode.XY, left, ahead, snap, 0.0, None)
        pushed.append(abs(state.axes[1]) > 0.5)
    return pushed


def test_off_it_taps_and_looks_at_a_stuck_arm_for_ever() -> None:
    pushed = _pushes_against_a_stuck_arm(0.0, [0.01] * 100)
    assert sum(pushed[-30:]) <= 10  # one tap, a reaction time's look: about one tick in four deflected


def test_after_its_patience_without_progress_it_pushes_through() -> None:
    pushed = _pushes_against_a_stuck_arm(2.0, [0.01] * 100)
    assert sum(pushed[:20]) <= 8  # within its patience it still taps and looks
    assert all(pushed[-60:])  # then it holds the stick: full deflection, no look, no let-go


def test_progress_keeps_it_patient() -> None:
    # Coming 4 mm closer every 1.5 s (more than noise, STALL_STEP_M) is progress: it goes on tapping and looking.
    remaining = [0.0149 - 0.004 * (i // 15) for i in range(60)]
    pushed = _pushes_against_a_stuck_arm(2.0, remaining)
    assert sum(pushed[-30:]) <= 10


def _hands_off_arm_heading(notice_m: float, decoy: np.ndarray) -> SimulatedOperator:
    """Hands off since t = 0, the arm moving at 5 cm/s along +x from (0.5, 0, 0.1) for 1 s; its target ahead and
    38 deg to the left (within a trusting person's hand-over cone), ``decoy`` wherever the test puts it."""
    params = dataclasses.replace(STILL, trust=1.0, wrong_object_notice_m=notice_m)
    objects = {"can": np.array([0.65, 0.12, 0.05]), "decoy": decoy}
    op = can_operator(params)
    op.trust.let_go(0.0)
    snap = None
    for i in range(11):
        t = i * TICK_S
        snap = see(op, t, np.array([0.5 + 0.05 * t, 0.0, 0.1]), objects)
    assert snap is not None
    target = objects["can"]
    op.trust.move(target - snap.ee, ControlMode.XY, float(np.linalg.norm(target - snap.ee)), target, snap, 0.0, "can")
    return op


def test_off_it_keeps_its_hands_off_while_the_arm_drives_for_a_decoy() -> None:
    op = _hands_off_arm_heading(0.0, np.array([0.6, 0.0, 0.07]))
    assert op.trust.released and op.counts["fight_episodes"] == 0


def test_on_it_takes_the_stick_when_the_arm_drives_for_another_object() -> None:
    op = _hands_off_arm_heading(0.1, np.array([0.6, 0.0, 0.07]))
    assert not op.trust.released and op.counts["fight_episodes"] == 1  # a failed probe against the robot
    assert op.trust.belief < 1.0


@pytest.mark.parametrize("decoy", [np.array([0.75, 0.0, 0.07]),  # straight ahead but beyond notice distance
                                   np.array([0.55, -0.08, 0.07])])  # near, but not where the arm is going
def test_on_it_lets_the_robot_drive_past_objects_it_is_not_heading_for(decoy: np.ndarray) -> None:
    op = _hands_off_arm_heading(0.1, decoy)
    assert op.trust.released


def test_the_recovery_fields_are_off_by_default_and_may_be_zero() -> None:
    default = draw_params(0, "P01")
    assert default.stall_patience_s == 0.0 and default.wrong_object_notice_m == 0.0
    pop = Population.from_mapping({"stall_patience_s": 8.0, "wrong_object_notice_m": 0.0}, "f.toml")
    on = draw_params(0, "P01", pop)
    assert on.stall_patience_s == 8.0
    # The same person otherwise: the mechanisms are not draws.
    assert dataclasses.replace(on, stall_patience_s=0.0) == default
    for name in RECOVERY_FIELDS:
        with pytest.raises(ConfigError):
            Population.from_mapping({name: -1.0}, "f.toml")


def _pilot_attempt(pilot_seed: int, code: str, task_name: str, treatment: str, params: OperatorParams,
                   settings: SimSettings | None = None) -> tuple[AttemptResult, SimulatedOperator]:
    """Participant ``code``'s first attempt of ``task_name`` under ``treatment`` in a pilot of ``pilot_seed`` on
    the paper's protocol, as the pilot runs it (its world, operator and attempt seeds), with ``params``: the
    result and the operator after it. ``task_name`` "practice/<i>" is the i-th practice task (1-based), under
    its own treatment; ``settings``: the world's (default: ``default_settings()``)."""
    from study.protocol import load_protocol
    from study.session import attempt_seed, build_policy, protocol_mapper
    from study.simulated import plan_from_scene, stable_seed
    from study.trial import run_attempt
    from study.worlds.from_protocol import simulated_world

    protocol = load_protocol(REPO / "protocols" / "paper.toml")
    if task_name.startswith("practice/"):
        practice = protocol.practice[int(task_name.split("/")[1]) - 1]
        scene, time_limit_s, treatment, key = (protocol.scene_for(practice), practice.time_limit_s,
                                               practice.treatment, task_name)
    else:
        task = next(t for t in protocol.tasks if t.name == task_name)
        scene, time_limit_s, key = task.load_scene(), task.time_limit_s, f"task/{task_name}/{treatment}/attempt"
    world = simulated_world(protocol, seed=stable_seed("world", pilot_seed, code) % (2**31), settings=settings)
    try:
        op = SimulatedOperator(params, stable_seed("operator", pilot_seed, code), world.gripper,
                               speed_m_s=protocol.speed_m_s)
        op.begin_attempt(plan_from_scene(scene), f"{key}/1", table_height_m=scene.table.height)
        with op:
            result = run_attempt(world, op, build_policy(protocol, treatment, scene),
                                 scene, control_rate_hz=protocol.control_rate_hz,
                                 perception_rate_hz=protocol.perception_rate_hz, time_limit_s=time_limit_s,
                                 on_sample=lambda row: None, on_intents=lambda t, s: None,
                                 seed=attempt_seed(code, key, 1), mapper=protocol_mapper(protocol))
    finally:
        world.close()
    return result, op


@pytest.mark.slow
def test_the_seed_2_participant_stuck_under_vosa_gets_out_with_stall_patience_on() -> None:
    """With --seed 2, P05 took 278 s for pick and place under VOSA (everyone else 54-62 s): VOSA held the lifted
    can about 1 cm below its carry height and it tapped the stick up and looked, for minutes. Noticing that nothing
    progressed, it pushes through and carries on."""
    params = draw_params(2, "P05", Population(stall_patience_s=8.0))
    result, _ = _pilot_attempt(2, "P05", "pick_and_place", "vosa", params)
    assert result.success and result.completion_time_s < 120.0


# The second drink of shelving (P01's FAST attempt that ran into the time limit, issue 20): the tool 3.7 cm to
# the left of the drink's lane, 5 mm past the line-up point, the first drink on the shelf to the right and
# beyond it, the crackers to the left; it had seen the robot drawn to both.
DRINK_B = np.array([0.66, 0.30, 0.07])
SHELVING = {"drink_a": np.array([0.916, -0.166, 0.32]), "crackers": np.array([0.64, 0.60, 0.10]),
            "drink_b": DRINK_B}


def _line_up_correction(lost_line_ups: int) -> np.ndarray:
    """Its stick direction (base frame) going back to its lane in front of the second drink, having lost its
    line-up ``lost_line_ups`` times in this sub-goal."""
    op = SimulatedOperator(STILL, 1, GEN3_GRIPPER)
    op.begin_attempt([SubGoal("drink_b", np.array([0.898, -0.029, 0.32]), half_width_m=0.035,
                              half_height_m=0.07)], "k")
    op.motion.judgement = np.zeros(3)
    op.trust.attractors = {"crackers": None, "drink_a": None}
    op.motion.lost_line_ups = lost_line_ups
    ee = np.array([0.58, 0.337, 0.07])
    snap = None
    for i in range(5):  # the arm at rest
        snap = see(op, i * TICK_S, ee, SHELVING)
    assert snap is not None
    grasp.grasp(op, op.progress.goal, snap)
    return op.stick.last_command.copy()


def test_in_front_of_the_second_drink_it_backs_off_instead_of_correcting_toward_the_shelved_drink() -> None:
    # The half of the loop: the correction to its lane (mostly -y) points at the first drink too, so it is turned
    # into a move back along -x; each push in then drifts off the lane again (SAG's stale goal to the left).
    command = _line_up_correction(0)
    assert command[0] < -0.9 and abs(command[1]) < 0.3


def test_having_lost_its_line_up_that_often_it_corrects_straight_for_its_lane() -> None:
    assert _line_up_correction(recovery.LINE_UP_TRIES - 1)[0] < -0.9  # not yet
    command = _line_up_correction(recovery.LINE_UP_TRIES)
    assert command[1] < -0.9  # toward the drink's lane, where the robot's pull does not follow


def test_it_still_steers_around_an_attractor_beside_its_object() -> None:
    # The same, but the attractor stands beside the drink's lane and in front of it (a decoy of deceptive
    # grasping): it keeps its stick off it however often it lost its line-up.
    op = SimulatedOperator(STILL, 1, GEN3_GRIPPER)
    op.begin_attempt([SubGoal("drink_b", None, half_width_m=0.035, half_height_m=0.07)], "k")
    op.trust.attractors = {"crackers": None, "drink_a": None}
    op.motion.lost_line_ups = recovery.LINE_UP_TRIES
    ee = np.array([0.58, 0.337, 0.07])
    beside = dict(SHELVING, drink_a=np.array([0.62, 0.22, 0.07]))
    snap = see(op, 0.0, ee, beside)
    assert recovery.attractors_passed_over(op, snap, DRINK_B, 0.035) == frozenset()
    assert recovery.attractors_passed_over(op, see(op, 0.1, ee, SHELVING), DRINK_B, 0.035) == {"drink_a"}


def test_it_counts_the_line_ups_it_loses_and_starts_afresh_with_the_next_sub_goal() -> None:
    op = SimulatedOperator(STILL, 1, GEN3_GRIPPER)
    goal = SubGoal("drink_b", None, half_width_m=0.035, half_height_m=0.07)
    op.begin_attempt([goal, goal], "k")
    op.motion.judgement = np.zeros(3)
    lane = np.array([0.57, 0.30, 0.07])  # on the lane at the line-up point
    t = 0.0
    for k in range(3):
        for ee in (lane, lane + np.array([0.0, 0.04, 0.0])):  # lined up, then 4 cm off the lane
            t += TICK_S
            grasp.grasp(op, goal, see(op, t, ee, {"drink_b": DRINK_B}))
        assert op.motion.lost_line_ups == k + 1
    finish_subgoal(op)
    assert op.motion.lost_line_ups == 0


def _lined_up_push(lost_line_ups: int, drift_sides: float, lean: float) -> np.ndarray:
    """Its stick direction (base frame) lined up on the second drink's lane, fingertips well short of the face,
    having lost its line-up ``lost_line_ups`` times in this sub-goal, ``drift_sides`` the sum of the sides the
    tool had drifted to (+1: +y), with ``pull_lean`` = ``lean``."""
    op = SimulatedOperator(dataclasses.replace(STILL, pull_lean=lean), 1, GEN3_GRIPPER)
    op.begin_attempt([SubGoal("drink_b", None, half_width_m=0.035, half_height_m=0.07)], "k")
    op.motion.judgement = np.zeros(3)
    op.motion.lined_up = True
    op.motion.lost_line_ups = lost_line_ups
    op.motion.drift_sides = drift_sides
    ee = np.array([0.56, 0.30, 0.07])  # on the lane, level with the drink, 6.5 cm before its face
    snap = None
    for i in range(5):
        snap = see(op, i * TICK_S, ee, {"drink_b": DRINK_B})
    assert snap is not None
    grasp.grasp(op, op.progress.goal, snap)
    return op.stick.last_command.copy()


def test_dragged_off_its_lane_to_one_side_that_often_it_leans_against_the_pull_before_it_comes() -> None:
    tries = recovery.LINE_UP_TRIES
    straight = _lined_up_push(tries, tries, 0.0)  # off: straight on
    assert straight[0] > 0.99 and abs(straight[1]) < 1e-9
    assert abs(_lined_up_push(tries - 1, tries - 1, 1.0)[1]) < 1e-9  # not yet
    lean = _lined_up_push(tries, tries, 1.0)  # always drawn to +y: 45 degrees toward -y
    assert lean[0] > 0.5 and lean[1] / lean[0] == pytest.approx(-1.0)
    half = _lined_up_push(tries, -tries / 2, 1.0)  # drawn to -y three times in four: half of it, toward +y
    assert half[1] / half[0] == pytest.approx(0.5)
    assert abs(_lined_up_push(2 * tries, 0.0, 1.0)[1]) < 1e-9  # as often either way: no lean


def test_pull_lean_is_a_recovery_field_off_by_default_and_out_of_the_ids_while_off() -> None:
    from study.simulated.population import FIELDS_LEFT_OUT_AT_DEFAULT, population_identity

    assert "pull_lean" in RECOVERY_FIELDS and "pull_lean" in FIELDS_LEFT_OUT_AT_DEFAULT
    default = draw_params(0, "P01")
    assert default.pull_lean == 0.0
    on = draw_params(0, "P01", Population.from_mapping({"pull_lean": 1.0}, "f.toml"))
    assert on.pull_lean == 1.0 and dataclasses.replace(on, pull_lean=0.0) == default  # not a draw
    assert "pull_lean" not in population_identity(Population())
    assert population_identity(Population(pull_lean=1.0))["pull_lean"] == 1.0
    with pytest.raises(ConfigError, match="pull_lean"):
        Population.from_mapping({"pull_lean": -0.5}, "f.toml")


def test_it_adds_up_the_sides_it_drifted_to_and_starts_afresh_with_the_next_sub_goal() -> None:
    op = SimulatedOperator(STILL, 1, GEN3_GRIPPER)
    goal = SubGoal("drink_b", None, half_width_m=0.035, half_height_m=0.07)
    op.begin_attempt([goal, goal], "k")
    op.motion.judgement = np.zeros(3)
    lane = np.array([0.57, 0.30, 0.07])
    t = 0.0
    for side in (1.0, 1.0, -1.0):
        for ee in (lane, lane + np.array([0.0, 0.04 * side, 0.0])):  # lined up, then 4 cm to one side
            t += TICK_S
            grasp.grasp(op, goal, see(op, t, ee, {"drink_b": DRINK_B}))
    assert op.motion.lost_line_ups == 3 and op.motion.drift_sides == 1.0
    assert recovery.drift_side(0.0) == 0.0
    finish_subgoal(op)
    assert op.motion.drift_sides == 0.0


@pytest.mark.slow
def test_make_pilots_stuck_p04_takes_the_second_drink_leaning_against_sags_pull() -> None:
    """make pilot's P04 (seed 0, the second calibration's people) went in and backed out in front of the second
    drink of shelving under SAG until the 420 s limit: SAG's pull toward the drink's old place dragged each push
    in off its lane (292 lost line-ups; docs/pilot-findings.md). Leaning against the pull once it has lost its
    line-up LINE_UP_TRIES times, it takes the drink."""
    import tomllib

    from study.simulated import practice_factor

    values = tomllib.loads((REPO / "tests" / "operator" / "files" / "second-calibration.toml").read_text())
    population = Population.from_mapping({**values["population"], "pull_lean": 1.0}, "second-calibration.toml")
    drawn = draw_params(0, "P04", population)
    # In that pilot it had finished 10 attempts before this one (4 of practice, 6 of the other tasks).
    result, op = _pilot_attempt(0, "P04", "shelving", "sag",
                                drawn.practised(practice_factor(population, 10, drawn.practice_scale)))
    assert result.success and result.completion_time_s < 150.0  # 105.8 s; without the lean, the 420 s limit
    # It got there by the lean: it had lost its line-up at the second drink that often, mostly to SAG's side.
    assert op.motion.lost_line_ups >= recovery.LINE_UP_TRIES and op.motion.drift_sides > 0


@pytest.mark.slow
def test_make_pilots_stuck_p08_backs_out_of_practice_4_without_sliding_back_in() -> None:
    """make pilot's P08 (seed 0, the fourth calibration's people, FAST) ran practice 4 (guide past wrong, SAG) to
    its 180 s limit: a finger against the can, it backed out, came within its keep-off margin of the bottle
    beside it, and slid past the bottle forward (steer_forward_ratio), back against the can; for 170 s. Keeping
    off sideways alone while it backs out, it takes the can. Run in the world it was found in: FAST as it was
    then (a 1 cm contact margin, the shadow pass on); in today's FAST the finger meets the can otherwise and the
    attempt is another (97 s, 68 lost line-ups)."""
    import tomllib
    from dataclasses import replace

    from study.simulated import practice_factor
    from study.worlds.sim_settings import FAST

    values = tomllib.loads((REPO / "tests" / "operator" / "files" / "fourth-calibration.toml").read_text())
    population = Population.from_mapping(values["population"], "fourth-calibration.toml")
    drawn = draw_params(0, "P08", population)
    # Practice 4 comes after the three other practice attempts.
    params = drawn.practised(practice_factor(population, 3, drawn.practice_scale))
    then = replace(FAST, name="fast, fourth calibration", contact_margin_m=0.01, wrist_shadows=True)
    result, _ = _pilot_attempt(0, "P08", "practice/4", "sag", params, then)
    assert result.success and result.completion_time_s < 60.0
