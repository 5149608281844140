"""The operator population: the default reproduces the pilot's people exactly; its fields are checked."""

from __future__ import annotations

import math
from dataclasses import astuple
from pathlib import Path

import pytest

from study.errors import ConfigError
from study.simulated import Population, draw_params

# draw_params before populations existed (hard-coded lognormal(0.30, 0.25), lognormal(10 deg, 0.35), beta(4, 2),
# beta(5, 3), lognormal(0.25, 0.40)): (reaction_time_s, direction_noise_rad, trust, skill, switch_pause_s).
BEFORE = {
    (0, "P01"): (0.24339636057592046, 0.23797896257122372, 0.8300200478238886, 0.8195887191894707,
                 0.3795624440879137),
    (0, "P02"): (0.2857245033481892, 0.2533619468712847, 0.6266211739417259, 0.7569797652818445,
                 0.46496447579528877),
    (7, "P13"): (0.3001013093062807, 0.1256904679784195, 0.48081261935730696, 0.5305991607917827,
                 0.6919537201139958),
    (123, "S001"): (0.4787578228517816, 0.17787269652062868, 0.671105462006685, 0.8273529403139575,
                    0.8686862419858468),
}


@pytest.mark.parametrize("key", sorted(BEFORE))
def test_the_default_population_draws_the_same_people_as_before(key: tuple[int, str]) -> None:
    # The let-go propensity came later and is drawn last: the five parameters before it are unchanged.
    assert astuple(draw_params(*key))[:5] == BEFORE[key]
    assert astuple(draw_params(*key, Population())) == astuple(draw_params(*key))


def test_a_population_moves_the_draws_it_names_and_keeps_the_others() -> None:
    low = Population(skill_mean=0.3)
    codes = [f"P{i:03d}" for i in range(200)]
    base = [draw_params(1, c) for c in codes]
    moved = [draw_params(1, c, low) for c in codes]
    assert sum(p.skill for p in moved) / 200 < sum(p.skill for p in base) / 200 - 0.2
    # The draws before skill in the stream are the same person's.
    assert [p.reaction_time_s for p in moved] == [p.reaction_time_s for p in base]
    assert [p.trust for p in moved] == [p.trust for p in base]
    slow = draw_params(1, "P001", Population(reaction_median_s=0.6))
    assert math.isclose(slow.reaction_time_s, min(0.8, 2 * base[1].reaction_time_s))


def test_from_mapping_takes_known_fields_in_range() -> None:
    pop = Population.from_mapping({"trust_mean": 0.5, "skill_concentration": 20}, "sweep.toml")
    assert pop == Population(trust_mean=0.5, skill_concentration=20.0)
    assert Population.from_mapping({}, "sweep.toml") == Population()


@pytest.mark.parametrize(("values", "message"), [
    ({"skil_mean": 0.5}, "population.skil_mean: expected one of reaction_median_s"),
    ({"skill_mean": 1.0}, "population.skill_mean: expected a number > 0 and < 1, got 1.0"),
    ({"trust_concentration": 0}, "population.trust_concentration: expected a number > 0, got 0"),
    ({"noise_log_sd": -0.1}, "population.noise_log_sd: expected a number >= 0 and <= 5"),
    ({"reaction_median_s": True}, "population.reaction_median_s: expected a number > 0, got True"),
    ({"reaction_median_s": "fast"}, "population.reaction_median_s: expected a number > 0, got 'fast'"),
])
def test_from_mapping_refuses_unknown_names_and_values_out_of_range(values: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        Population.from_mapping(values, "sweep.toml")
    assert str(info.value).startswith(f"sweep.toml: {message}")


def test_a_pilot_stores_its_population_and_refuses_another(tmp_path: Path) -> None:
    from study.errors import UserError
    from study.pilot import pilot_population, prepare_pilot
    from study.storage import StudyStore

    db = tmp_path / "pilot.db"
    protocol = Path(__file__).parent / "protocols" / "tiny.toml"
    low = Population(skill_mean=0.3)
    assert prepare_pilot(db, protocol, 2, seed=1, population=low) == ["P01", "P02"]
    with StudyStore.open(db, verify=False) as store:
        assert pilot_population(store) == low
    assert prepare_pilot(db, protocol, 3, seed=1, population=low) == ["P01", "P02", "P03"]
    with pytest.raises(UserError, match=r"another operator population \(skill_mean: 0.3 -> 0.625\)"):
        prepare_pilot(db, protocol, 3, seed=1)
