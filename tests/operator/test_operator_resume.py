"""Out of the loop: taking the stick back from a robot that drove alone, a person first holds it still to see where
the arm is (docs/simulated-participants.md section 3.2): ``resume_pause_s``, a population field, 0 (off) by
default: off, the operator does what it did before it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from study.errors import ConfigError
from study.simulated import AttemptExperience, OperatorParams, SimulatedOperator, draw_params
from study.simulated.population import Population
from study.simulated.trust import WATCH_START_S
from study.worlds.kinematic import KinematicScene
from tests.operator.conftest import run_double
from tests.support.operator_views import can_operator, see
from vosa.joystick import ControlMode, JoystickState

TICK_S = 0.1
# Trust 1: a 70 degree hand-over cone; noise 1e-9 rad: the stick points where it decides.
TRUSTING = OperatorParams(0.3, 1e-9, trust=1.0, skill=0.5, switch_pause_s=0.5)
CAN = np.array([0.70, 0.0, 0.1])
START = np.array([0.5, 0.0, 0.1])


def _take_back(params: OperatorParams, arm: list[np.ndarray], *, remaining_m: float | None = None,
               watching: bool = False) -> tuple[SimulatedOperator, JoystickState, float]:
    """Hands off since t = 0 (a let-go probe, or ``watching`` from the start), the arm at ``arm[i]`` at tick i,
    its target the can ahead: each tick it drives toward the can (``Trust.move``) until it takes the stick
    back. The operator, its stick that tick and the time (s). remaining_m: how far it believes it still has to
    go (default: the distance to the can)."""
    op = can_operator(params)
    if watching:
        op.trust.watching = True
        op.trust.start_watching(0.0)
    else:
        op.trust.let_go(0.0)
    for i, ee in enumerate(arm):
        t = i * TICK_S
        snap = see(op, t, ee, {"can": CAN})
        left = float(np.linalg.norm(CAN - ee)) if remaining_m is None else remaining_m
        state = op.trust.move(CAN - ee, ControlMode.XY, left, CAN, snap, 0.0, "can")
        if not op.trust.released:
            return op, state, t
    raise AssertionError("it never took the stick back")


def _drives_then_stops(drive_s: float, still_s: float = 2.0) -> list[np.ndarray]:
    """The arm moving at 5 cm/s toward the can for ``drive_s``, then standing still for ``still_s``."""
    moving = [START + np.array([0.05 * i * TICK_S, 0.0, 0.0]) for i in range(round(drive_s / TICK_S))]
    return moving + [moving[-1]] * round(still_s / TICK_S)


def _deflected(state: JoystickState) -> bool:
    return any(abs(a) > 0.5 for a in state.axes[:2])


@pytest.mark.parametrize("tempo", [1.0, 1.6])
def test_taking_the_stick_back_from_a_robot_that_drove_alone_and_stopped_it_holds_it_still(tempo: float) -> None:
    params = dataclasses.replace(TRUSTING, resume_pause_s=3.0, tempo=tempo)
    op, state, t = _take_back(params, _drives_then_stops(2.0))
    assert not _deflected(state) and op.counts["resume_pauses"] == 1
    assert op.stick.hold_until - t == pytest.approx(3.0 * tempo) == pytest.approx(params.resume_hold_s)
    assert op.counts["fight_episodes"] == 0  # the arm stopped by itself: not a fight


def test_the_pause_holds_the_stick_through_the_operators_ticks_and_then_it_pushes() -> None:
    arm = _drives_then_stops(2.0)
    op, _, t = _take_back(dataclasses.replace(TRUSTING, resume_pause_s=1.0), arm)
    op.clock.first = 0.0
    still = arm[-1]
    states = []
    for k in range(1, 16):
        now = t + k * TICK_S
        see(op, now, still, {"can": CAN})
        states.append(op.read(now))
    held = [not _deflected(s) for s in states]
    assert all(held[:9])  # 1 s from the take-over: the stick centred
    assert any(not h for h in held[10:])  # then it pushes for the can


def test_not_after_a_fight_the_arm_heading_elsewhere() -> None:
    arm = _drives_then_stops(2.0, 0.0)
    # The arm turns off to the right, 90 degrees off the can (outside the hand-over cone) without slowing down.
    aside = [arm[-1] - np.array([0.0, 0.05 * i * TICK_S, 0.0]) for i in range(1, 20)]
    op, state, _ = _take_back(dataclasses.replace(TRUSTING, resume_pause_s=3.0), arm + aside)
    assert op.counts["fight_episodes"] == 1 and op.counts["resume_pauses"] == 0
    assert _deflected(state)  # it pushes at once: that is urgent


def test_not_when_the_arm_never_moved_a_teleop_attempt_started_hands_off() -> None:
    arm = [START] * round((WATCH_START_S + 1.0) / TICK_S)
    op, state, t = _take_back(dataclasses.replace(TRUSTING, resume_pause_s=3.0), arm, watching=True)
    assert t >= WATCH_START_S and op.counts["watch_starts"] == 1
    assert op.counts["resume_pauses"] == 0 and _deflected(state)


def test_not_when_the_arm_moved_alone_for_less_than_its_reaction_time() -> None:
    # Moving for 0.6 s from the let-go, of which its delayed view judges the robot alone on one tick (0.1 s).
    op, state, _ = _take_back(dataclasses.replace(TRUSTING, resume_pause_s=3.0), _drives_then_stops(0.6))
    assert op.counts["handover_ticks"] >= 1 and op.counts["resume_pauses"] == 0 and _deflected(state)


def test_pushing_through_a_stall_of_a_robot_that_drove_alone_starts_with_the_pause() -> None:
    # The arm creeps toward the can, but what it believes it still has to go does not shrink (a stall).
    arm = [START + np.array([0.05 * i * TICK_S, 0.0, 0.0]) for i in range(60)]
    params = dataclasses.replace(TRUSTING, resume_pause_s=3.0, stall_patience_s=2.0)
    op, state, _ = _take_back(params, arm, remaining_m=0.05)
    assert op.trust.pushing_through and op.counts["fight_episodes"] == 0
    assert op.counts["resume_pauses"] == 1 and not _deflected(state)


def test_off_it_pushes_at_once_as_before() -> None:
    arm = _drives_then_stops(2.0)
    on_t = _take_back(dataclasses.replace(TRUSTING, resume_pause_s=3.0), arm)[2]
    op, state, t = _take_back(TRUSTING, arm)
    assert t == on_t and _deflected(state) and op.counts["resume_pauses"] == 0
    assert op.stick.hold_until < t


def test_the_field_is_off_by_default_not_a_draw_and_scaled_by_tempo() -> None:
    default = draw_params(0, "P01")
    assert default.resume_pause_s == 0.0 and default.resume_hold_s == 0.0
    on = draw_params(0, "P01", Population.from_mapping({"resume_pause_s": 3.0}, "f.toml"))
    assert dataclasses.replace(on, resume_pause_s=0.0) == default
    slow = draw_params(0, "P01", Population(resume_pause_s=3.0, tempo_log_sd=0.5))
    assert slow.resume_hold_s == pytest.approx(3.0 * slow.tempo) and slow.tempo != 1.0
    assert slow.practised(2.0).resume_hold_s == pytest.approx(6.0 * slow.tempo)
    assert Population.from_mapping({"resume_pause_s": 0}, "f.toml") == Population()


@pytest.mark.parametrize("value", [-0.5, "3", True, float("nan")])
def test_a_bad_resume_pause_is_refused(value: object) -> None:
    with pytest.raises(ConfigError, match="resume_pause_s"):
        Population.from_mapping({"resume_pause_s": value}, "f.toml")


def test_the_count_is_stored_only_when_it_paused() -> None:
    assert "resume_pauses" not in AttemptExperience(ticks=5).payload()
    stored = AttemptExperience(ticks=5, resume_pauses=2).payload()
    assert stored["resume_pauses"] == 2 and AttemptExperience(**stored) == AttemptExperience(ticks=5, resume_pauses=2)


def test_under_sag_a_trusting_person_pauses_on_taking_the_stick_back_and_takes_longer(
        pick_and_place: KinematicScene) -> None:
    trusting = next(f"P{i:02d}" for i in range(1, 60) if draw_params(1, f"P{i:02d}").trust > 0.8)
    p = draw_params(1, trusting)
    off = run_double(pick_and_place, "sag", code=trusting, params=p)
    on = run_double(pick_and_place, "sag", code=trusting, params=dataclasses.replace(p, resume_pause_s=3.0))
    assert off.result.success and on.result.success
    assert off.experience.resume_pauses == 0 and on.experience.resume_pauses > 0
    assert on.result.completion_time_s > off.result.completion_time_s
    teleop = run_double(pick_and_place, "teleop", code=trusting, params=dataclasses.replace(p, resume_pause_s=3.0))
    assert teleop.experience.resume_pauses == 0  # the arm never drives alone
