"""Issue 21's per-person mechanisms: the tempo of its pauses, its tolerance, its glances mid-motion, the practice
effect, and people who never hand control to the robot; each drawn from a ``Population`` field and off (exactly
today's person) by default."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from study.errors import ConfigError
from study.pilot import attempts_done, operator_factory
from study.protocol import load_protocol
from study.scenes import load_scene
from study.simulated import OperatorParams, Population, draw_params, practice_factor
from study.storage import StudyStore
from study.worlds.gripper import GEN3_GRIPPER
from study.worlds.kinematic import KinematicScene
from tests.operator.conftest import Run, run_double

REPO = Path(__file__).resolve().parents[2]
OLD_FIELDS = ("reaction_time_s", "direction_noise_rad", "trust", "skill", "switch_pause_s", "let_go_propensity")
ON = Population(tempo_log_sd=0.4, tolerance_log_sd=0.3, keeps_control_share=0.5)


def _codes(n: int) -> list[str]:
    return [f"S{i}" for i in range(n)]


def test_off_by_default_everyone_is_the_person_drawn_before_the_mechanisms() -> None:
    for code in _codes(50):
        p = draw_params(2, code)
        assert (p.tempo, p.tolerance_factor, p.keeps_control, p.glance_hz) == (1.0, 1.0, False, 0.0)
        # The same person the six draws alone give: nothing before them moved.
        assert p == OperatorParams(**{name: getattr(p, name) for name in OLD_FIELDS})
        assert p.switch_hold_s == p.switch_pause_s and p.look_s == p.reaction_time_s
    assert practice_factor(Population(), 0) == 1.0 and practice_factor(Population(practice_rate=2.0), 7) == 1.0
    p = draw_params(2, "S1")
    assert p.practised(1.0) is p


def test_new_draws_come_after_every_old_one_and_keeps_control_last() -> None:
    for code in _codes(30):
        base, on = draw_params(5, code), draw_params(5, code, ON)
        assert all(getattr(base, n) == getattr(on, n) for n in OLD_FIELDS)
        # keeps_control is drawn after tempo and tolerance: its share leaves them as they were.
        no_share = draw_params(5, code, replace(ON, keeps_control_share=0.0))
        assert (no_share.tempo, no_share.tolerance_factor) == (on.tempo, on.tolerance_factor)


def test_tempo_and_tolerance_are_lognormals_of_median_one_with_their_log_sd() -> None:
    people = [draw_params(0, code, ON) for code in _codes(600)]
    for values, log_sd in (([p.tempo for p in people], 0.4), ([p.tolerance_factor for p in people], 0.3)):
        logs = np.log(values)
        assert abs(float(np.median(logs))) < 0.05
        assert abs(float(np.std(logs)) - log_sd) < 0.04
        assert min(values) >= 0.4 and max(values) <= 3.0  # the clip ranges
    share = np.mean([p.keeps_control for p in people])
    assert abs(share - 0.5) < 0.06
    assert not any(draw_params(0, code, replace(ON, keeps_control_share=0.0)).keeps_control for code in _codes(100))
    assert all(draw_params(0, code, replace(ON, keeps_control_share=1.0)).keeps_control for code in _codes(100))


def test_the_new_fields_have_ranges_a_sweep_file_is_checked_against() -> None:
    pop = Population.from_mapping({"practice_gain": 0, "keeps_control_share": 1, "tempo_log_sd": 0,
                                   "glance_rate_hz": 0}, "f.toml")
    assert (pop.practice_gain, pop.keeps_control_share, pop.glance_rate_hz) == (0.0, 1.0, 0.0)
    for name, bad in (("keeps_control_share", 1.2), ("practice_gain", -0.1), ("practice_rate", 0.0),
                      ("tempo_log_sd", -1.0), ("glance_rate_hz", -0.5)):
        with pytest.raises(ConfigError, match=name):
            Population.from_mapping({name: bad}, "f.toml")


def test_derived_pauses_and_tolerances_scale_with_tempo_and_tolerance_factor() -> None:
    p = OperatorParams(0.3, 0.17, trust=0.5, skill=0.5, switch_pause_s=0.6)
    slow = replace(p, tempo=2.0, tolerance_factor=1.5)
    assert slow.switch_hold_s == pytest.approx(1.2) and slow.look_s == pytest.approx(0.6)
    assert slow.tolerance_xy_m == pytest.approx(1.5 * p.tolerance_xy_m)
    assert slow.tolerance_z_m == pytest.approx(1.5 * p.tolerance_z_m)
    assert slow.judgement_sd_m == p.judgement_sd_m and slow.reaction_time_s == p.reaction_time_s


def test_practice_factor_is_a_power_law_in_the_attempts_done() -> None:
    pop = Population(practice_gain=1.0, practice_rate=0.5)
    factors = [practice_factor(pop, n) for n in range(12)]
    assert factors[0] == pytest.approx(2.0) and factors[3] == pytest.approx(1.5) and factors[8] == pytest.approx(4 / 3)
    assert all(a > b > 1.0 for a, b in itertools.pairwise(factors))
    p = OperatorParams(0.3, 0.17, trust=0.5, skill=0.5, switch_pause_s=0.6, tempo=1.2)
    practised = p.practised(1.5)
    assert practised.tempo == pytest.approx(1.8) and practised.direction_noise_rad == pytest.approx(0.255)
    assert practised.reaction_time_s == p.reaction_time_s and practised.tolerance_xy_m == p.tolerance_xy_m


def test_people_differ_in_how_unfamiliar_they_are_at_first_when_the_practice_gain_spreads() -> None:
    spread = Population(practice_gain=0.8, practice_gain_log_sd=0.6)
    people = [draw_params(3, code, spread) for code in _codes(600)]
    logs = np.log([p.practice_scale for p in people])
    assert abs(float(np.median(logs))) < 0.06 and abs(float(np.std(logs)) - 0.6) < 0.05
    assert all(0.1 <= p.practice_scale <= 5.0 for p in people)  # the clip range
    # Drawn last: every other parameter is the person's without the spread.
    for code in _codes(30):
        same = draw_params(3, code, replace(spread, practice_gain_log_sd=0.0))
        assert same.practice_scale == 1.0
        assert replace(draw_params(3, code, spread), practice_scale=1.0) == same
    # Its scale multiplies the population's gain, first attempt and later alike; 1 is the population's factor.
    assert practice_factor(spread, 0, 2.0) == pytest.approx(1.0 + 1.6)
    assert practice_factor(spread, 3, 0.5) == pytest.approx(1.0 + 0.4 * 0.5)
    assert practice_factor(spread, 5, 1.0) == practice_factor(spread, 5)
    assert practice_factor(Population(practice_gain_log_sd=0.6), 0, 3.0) == 1.0  # no gain, no practice effect
    with pytest.raises(ConfigError, match="practice_gain_log_sd"):
        Population.from_mapping({"practice_gain_log_sd": -0.2}, "f.toml")


def _pauses_after_b(run: Run) -> list[int]:
    """Ticks the stick stays centred after each press of B (button 1) that leaves it centred."""
    states, gaps = run.states, []
    for i, state in enumerate(states[:-1]):
        if state.buttons[1] and not any(abs(a) > 0.05 for a in state.axes[:2]):
            j = i + 1
            while j < len(states) and not any(abs(a) > 0.05 for a in states[j].axes[:2]):
                j += 1
            gaps.append(j - i - 1)
    return gaps


def test_a_slower_tempo_holds_the_stick_still_longer_after_b_and_takes_longer(pick_and_place: KinematicScene) -> None:
    p = replace(draw_params(1, "P03"), let_go_propensity=0.0)
    base = run_double(pick_and_place, "teleop", code="P03", params=p)
    slow = run_double(pick_and_place, "teleop", code="P03", params=replace(p, tempo=2.5))
    assert base.result.success and slow.result.success
    # Each pause after B is switch_hold_s long (10 Hz ticks): 2.5 times as long.
    assert np.mean(_pauses_after_b(slow)) > 2.0 * np.mean(_pauses_after_b(base))
    assert slow.result.completion_time_s > base.result.completion_time_s + 5.0


def test_glances_mid_motion_stop_it_for_a_look_and_cost_more_at_a_slower_tempo(
        pick_and_place: KinematicScene) -> None:
    assert draw_params(1, "P03").glance_hz == 0.0
    assert draw_params(1, "P03", Population(glance_rate_hz=0.7)).glance_hz == 0.7  # the population's, not a draw
    p = replace(draw_params(1, "P03"), let_go_propensity=0.0)
    base = run_double(pick_and_place, "teleop", code="P03", params=p)
    glancing = run_double(pick_and_place, "teleop", code="P03", params=replace(p, glance_hz=1.0))
    slow = run_double(pick_and_place, "teleop", code="P03", params=replace(p, glance_hz=1.0, tempo=2.5))
    assert base.result.success and glancing.result.success and slow.result.success
    centred = [sum(not any(abs(a) > 0.05 for a in s.axes[:2]) and not any(s.buttons) for s in r.states)
               for r in (base, glancing)]
    assert centred[1] > centred[0] + 20  # ticks hands off: its looks, about 1 / s
    assert base.result.completion_time_s + 5.0 < glancing.result.completion_time_s < slow.result.completion_time_s


def test_a_looser_tolerance_makes_fewer_corrections(pick_and_place: KinematicScene) -> None:
    p = replace(draw_params(1, "P02"), let_go_propensity=0.0)
    strict = run_double(pick_and_place, "teleop", code="P02", params=replace(p, tolerance_factor=0.5))
    loose = run_double(pick_and_place, "teleop", code="P02", params=replace(p, tolerance_factor=2.0))
    assert strict.result.success and loose.result.success
    assert loose.result.completion_time_s < strict.result.completion_time_s
    assert loose.result.mode_switches <= strict.result.mode_switches


@pytest.mark.parametrize("code", ["P01", "P04"])
def test_under_teleop_one_who_keeps_control_never_mistakes_its_own_turns_for_a_pull(
        pick_and_place: KinematicScene, code: str) -> None:
    p = replace(draw_params(1, code), let_go_propensity=0.0)
    normal = run_double(pick_and_place, "teleop", code=code, params=p)
    keeper = run_double(pick_and_place, "teleop", code=code, params=replace(p, keeps_control=True))
    assert normal.result.success and keeper.result.success
    assert normal.experience.probes > 0  # it lets go now and then to see, and the arm stops
    assert (keeper.experience.fight_ticks, keeper.experience.probes) == (0, 0)
    assert keeper.result.completion_time_s < normal.result.completion_time_s


def test_one_who_keeps_control_never_hands_it_over(pick_and_place: KinematicScene) -> None:
    trusting = next(f"P{i:02d}" for i in range(1, 60) if draw_params(1, f"P{i:02d}").trust > 0.8)
    p = replace(draw_params(1, trusting), let_go_propensity=1.0)  # it would start every attempt hands off
    normal = run_double(pick_and_place, "sag", code=trusting, params=p)
    keeper = run_double(pick_and_place, "sag", code=trusting, params=replace(p, keeps_control=True))
    assert normal.experience.watch_starts == 1 and normal.experience.handover_ticks > 0
    assert keeper.result.success, keeper.result.reason
    e = keeper.experience
    assert (e.watch_starts, e.probes, e.probe_successes) == (0, 0, 0)
    # The assistance moved the arm on its own: it fought that and kept its hand on the stick from then on.
    assert e.fight_episodes > 0
    assert e.handover_ticks < 0.2 * normal.experience.handover_ticks


def test_the_practice_count_is_the_finished_attempts_in_the_store_and_survives_a_resume(tmp_path: Path) -> None:
    protocol = load_protocol(REPO / "protocols" / "paper.toml")
    db = tmp_path / "pilot.db"
    with StudyStore.create(db, protocol) as store:
        store.enroll("P01", simulated=True)
        store.enroll("P02", simulated=True)
        for outcome in ("success", "failure", "interrupted", "success"):
            store.finish_attempt(store.begin_attempt("P01", "pick_and_place", "teleop"), outcome)
        store.finish_attempt(store.begin_attempt("P02", "pick_and_place", "teleop"), "success")
        running = store.begin_attempt("P01", "shelving", "sag")  # the attempt the device is built for
        assert attempts_done(store, "P01") == 3 and attempts_done(store, "P02") == 1
    population = Population(practice_gain=1.0, practice_rate=0.5)
    scene = load_scene(REPO / "protocols" / "scenes" / "practice_teleop_grasp.toml")
    context = SimpleNamespace(step=SimpleNamespace(key="task/shelving/sag"), try_number=1, scene=scene)
    # A fresh process and a fresh store, as a resumed pilot: the count comes from the database.
    with StudyStore.open(db, verify=False) as store:
        person = draw_params(0, "P01", population)
        device = operator_factory(store, "P01", 0, 0.05, GEN3_GRIPPER, population)(context)  # type: ignore[arg-type]
        assert device.params.tempo == pytest.approx(person.tempo * 1.5)  # 1 + (3 + 1) ** -0.5
        assert device.params.direction_noise_rad == pytest.approx(person.direction_noise_rad * 1.5)
        store.finish_attempt(running, "success")
        later = operator_factory(store, "P01", 0, 0.05, GEN3_GRIPPER, population)(context)  # type: ignore[arg-type]
        assert later.params.tempo == pytest.approx(person.tempo * (1.0 + 1.0 / math.sqrt(5.0)))
        off = operator_factory(store, "P01", 0, 0.05, GEN3_GRIPPER)(context)  # type: ignore[arg-type]
        assert off.params == draw_params(0, "P01")
        # With the gain spread, the person's own scale multiplies the gain.
        spread = replace(population, practice_gain_log_sd=0.8)
        scale = draw_params(0, "P01", spread).practice_scale
        assert scale != 1.0
        own = operator_factory(store, "P01", 0, 0.05, GEN3_GRIPPER, spread)(context)  # type: ignore[arg-type]
        assert own.params.tempo == pytest.approx(person.tempo * (1.0 + scale / math.sqrt(5.0)))
