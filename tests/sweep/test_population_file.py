"""The population file (study.population_file): the shipped hand-set file is Population(); bad files are refused
in one line naming the file and the key; a sweep and a calibration file may name one as their base population,
without changing the cell ids or the fingerprint of the files that do not; calibrate's fitted.toml is one."""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pytest

from study.calibration.runner import FITTED_FILE, write_fitted
from study.calibration.spec import display, load_calibration
from study.errors import ConfigError
from study.population_file import load_population_file, population_file_text, response_model
from study.simulated import Population
from study.sweeps.cells import CELL_FILE, materialise, plan_cells
from study.sweeps.runner import prepare_cells
from study.sweeps.spec import load_sweep

REPO = Path(__file__).resolve().parents[2]
HAND_SET = REPO / "protocols" / "populations" / "hand-set.toml"
TINY = Path(__file__).parent / "protocols" / "tiny.toml"
TWO_BY_TWO = Path(__file__).parent / "protocols" / "two_by_two.toml"
# The cell ids without a base population file: those of the Population() defaults (issue 21's mechanism fields, off,
# changed them once; fields added since are left out while off, FIELDS_LEFT_OUT_AT_DEFAULT; a base file of the same
# values keeps them).
TWO_BY_TWO_IDS = ["9a0c073f-skill_mean=0.4-alpha_max=0.5", "e805c84c-skill_mean=0.4-alpha_max=0.8",
                  "c7a19cca-skill_mean=0.8-alpha_max=0.5", "64644ab7-skill_mean=0.8-alpha_max=0.8"]
QUICK_IDS = ["8c38619d-skill_mean=0.45-alpha_max=0.6", "3c21e8c5-skill_mean=0.45-alpha_max=0.8",
             "b0ae200d-skill_mean=0.8-alpha_max=0.6", "6aecfa17-skill_mean=0.8-alpha_max=0.8"]
# tests/calibration/files/toy.toml's fingerprint since the targets say which fit takes them (Target.answers), with
# the whole budget in it: a run folder started then is still resumed (it is one of the earlier fingerprints) ...
TOY_FINGERPRINT_WHOLE_BUDGET = "68416ea09bdfdd4569ddba1177dc2731f71bfb7f84be0a048573249d5f80ef0a"
# ... and the one since the rounds and the check pilots left it (a run can be given more of them).
TOY_FINGERPRINT = "56bb7215835f4a852784068fb8ba0bf09bf06723a911ff0843349e3698bde05e"

LOW_SKILL = '[source]\nkind = "hand-set"\ndoc = "a test"\n\n[population]\nskill_mean = 0.3\ntrust_mean = 0.5\n'
# A [responses] table of plain values (the response model's own keys are study.responses' to check).
RESPONSES = '\n[responses]\nnoise_sd = 0.8\n[responses.items.helpfulness.weights]\nfight = -0.25\n'


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_the_hand_set_file_is_the_default_population_with_every_field_written_out() -> None:
    loaded = load_population_file(HAND_SET)
    assert loaded.population == Population()
    assert set(tomllib.loads(HAND_SET.read_text())["population"]) == {f.name for f in fields(Population)}
    assert loaded.responses_table is None and loaded.responses is None
    assert loaded.source == {"kind": "hand-set", "doc": "docs/simulated-participants.md"}
    assert loaded.sha256 == hashlib.sha256(HAND_SET.read_bytes()).hexdigest()
    assert (REPO / loaded.source["doc"]).is_file()


def test_a_file_overrides_the_defaults_and_keeps_its_responses_table(tmp_path: Path) -> None:
    loaded = load_population_file(_write(tmp_path / "low.toml", LOW_SKILL + RESPONSES))
    assert loaded.population == Population(skill_mean=0.3, trust_mean=0.5)
    assert loaded.responses_table == {"noise_sd": 0.8, "items": {"helpfulness": {"weights": {"fight": -0.25}}}}
    assert loaded.responses == response_model(loaded.responses_table, loaded.name)
    assert loaded.record()["sha256"] == loaded.sha256 and loaded.record()["source"]["kind"] == "hand-set"


def test_the_writer_writes_what_the_reader_reads(tmp_path: Path) -> None:
    population = Population(skill_mean=0.41, let_go_concentration=7.5)
    source = {"kind": "hand-set", "doc": "docs/calibration.md"}
    text = population_file_text("line one\nline two", source, population, {"noise_sd": 1.0})
    assert text.startswith("# line one\n# line two\n\n[source]\n")
    loaded = load_population_file(_write(tmp_path / "p.toml", text))
    assert (loaded.population, loaded.responses_table, loaded.source) == (population, {"noise_sd": 1.0}, source)


CALIBRATION_SOURCE = ('[source]\nkind = "calibration"\ndoc = "d"\ncalibration = "c.toml"\ncalibration_sha256 = "0"\n'
                      "fitted_targets = 1\nheld_out_targets = 0\nfit_seed = 0\ncheck_seed = 9\nrounds = 1\n"
                      "simulations = 2\nsimulations_run = 2\nposterior_samples = 100\ncheck_pilots = 2\n"
                      "participants = 2\n")


@pytest.mark.parametrize(("text", "message"), [
    ("", "source: expected a table (the key is missing)"),
    ("[source]\nkind = 'hand-set'\ndoc = 'd'\n[populaton]\nskill_mean = 0.3\n",
     "populaton: expected no such key (unknown key; did you mean population?)"),
    ("colour = 1\n" + LOW_SKILL, "colour: expected no such key"),
    (LOW_SKILL + "[extra]\n", "extra: expected no such key"),
    (LOW_SKILL + "skil_mean = 0.4\n", "population.skil_mean: expected one of reaction_median_s"),
    (LOW_SKILL.replace("0.3", '"high"'), "population.skill_mean: expected a number > 0 and < 1, got 'high'"),
    (LOW_SKILL.replace("0.3", "1.5"), "population.skill_mean: expected a number > 0 and < 1, got 1.5"),
    ('[source]\nkind = "hand-set"\ndoc = "d"\npopulation = 3\n', "source.population: expected no such key"),
    ('[source]\nkind = "hand-set"\ndoc = "d"\n[population]\n[population.skill]\nmean = 1\n',
     "population.skill: expected one of"),
    (LOW_SKILL.replace('"hand-set"', '"fitted"'), 'source.kind: expected "calibration" or "hand-set"'),
    (LOW_SKILL.replace('doc = "a test"\n', ""), "source.doc: expected a non-empty string (the key is missing)"),
    (LOW_SKILL.replace('doc = "a test"', 'doc = "a"\nfit_seed = 0'),
     'source.fit_seed: expected a key of a calibration\'s [source] only (kind = "calibration")'),
    (LOW_SKILL.replace('doc = "a test"', 'doc = "a"\ndate = "yesterday"'), "source.date: expected a TOML date"),
    (CALIBRATION_SOURCE.replace("participants = 2\n", "date = 2026-12-24\n") + "[population]\n",
     "source.participants: expected an integer >= 0 (the key is missing)"),
    (CALIBRATION_SOURCE + "[population]\n", "source.date: expected a TOML date or date-time"),
    (CALIBRATION_SOURCE.replace("rounds = 1", "rounds = 1.5") + "date = 2026-12-24\n[population]\n",
     "source.rounds: expected an integer >= 0, got 1.5"),
    (LOW_SKILL + "responses = 3\n", "population.responses: expected one of"),
    (LOW_SKILL.replace("[population]", "responses = 3\n[population]"), "source.responses: expected no such key"),
    ("responses = 3\n" + LOW_SKILL, "responses: expected a table, got 3"),
    (LOW_SKILL + "[responses]\nwhen = 2026-12-24\n", "responses.when: expected a number, a string"),
    (LOW_SKILL + "[responses]\nnoise = nan\n", "responses.noise: expected a finite number, got nan"),
    ("[source\n", "(file): expected valid TOML"),
])
def test_a_bad_file_is_refused_in_one_line_naming_the_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path / "bad.toml", text)
    with pytest.raises(ConfigError) as info:
        load_population_file(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)
    assert message in str(info.value)


def test_a_calibration_source_with_every_key_reads_and_a_missing_file_or_folder_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "fit.toml", CALIBRATION_SOURCE + "date = 2026-12-24T03:00:00Z\n[population]\n")
    source = load_population_file(path).source
    assert source["date"] == "2026-12-24T03:00:00+00:00" and source["simulations_run"] == 2
    with pytest.raises(ConfigError, match=r"nope.toml: \(file\): expected an existing population TOML file"):
        load_population_file(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="expected an existing population TOML file, got 'not a file'"):
        load_population_file(tmp_path)


# ---------------------------------------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------------------------------------


def _sweep(tmp_path: Path, population: str | None) -> Path:
    key = "" if population is None else f'population = "{population}"\n'
    return _write(tmp_path / "sweep.toml", f'protocol = "{TINY}"\nparticipants = 2\nseed = 3\n{key}[factors]\n'
                                           '"population.skill_mean" = [0.4, 0.8]\n'
                                           '"assistance.alpha_max" = [0.5, 0.8]\n')


def test_without_a_population_key_the_cell_ids_are_those_of_before() -> None:
    assert [c.id for c in plan_cells(load_sweep(TWO_BY_TWO))] == TWO_BY_TWO_IDS
    assert [c.id for c in plan_cells(load_sweep(REPO / "protocols" / "sweeps" / "quick.toml"))] == QUICK_IDS


def test_the_hand_set_file_as_a_sweep_base_is_the_same_cells(tmp_path: Path) -> None:
    spec = load_sweep(_sweep(tmp_path, str(HAND_SET)))
    assert spec.population_file is not None and spec.population_file.population == Population()
    assert [c.id for c in plan_cells(spec)] == TWO_BY_TWO_IDS


def test_a_base_population_file_is_overridden_by_the_factors_and_makes_new_cells(tmp_path: Path) -> None:
    _write(tmp_path / "low.toml", LOW_SKILL)
    spec = load_sweep(_sweep(tmp_path, "low.toml"))  # relative to the sweep file
    cells = plan_cells(spec)
    assert [c.population for c in cells] == [Population(skill_mean=s, trust_mean=0.5) for s in (0.4, 0.4, 0.8, 0.8)]
    assert {c.id for c in cells}.isdisjoint(TWO_BY_TWO_IDS) and cells[0].responses is None
    # A response model in the base file is an input of every cell: other ids again.
    _write(tmp_path / "low.toml", LOW_SKILL + RESPONSES)
    with_responses = plan_cells(load_sweep(tmp_path / "sweep.toml"))
    assert {c.id for c in with_responses}.isdisjoint({c.id for c in cells})
    assert with_responses[0].responses == {"noise_sd": 0.8, "items": {"helpfulness": {"weights": {"fight": -0.25}}}}


def test_a_sweep_cell_stores_its_base_file_with_its_pilot(tmp_path: Path) -> None:
    from study.pilot import pilot_population, pilot_population_file, pilot_responses
    from study.storage import StudyStore

    base = _write(tmp_path / "low.toml", LOW_SKILL + RESPONSES)
    spec = load_sweep(_sweep(tmp_path, "low.toml"))
    (tmp_path / "out").mkdir()
    cells, codes, _ = prepare_cells(spec, tmp_path / "out", plan_cells(spec)[:1])
    folder = tmp_path / "out" / "cells" / cells[0].id
    record = (folder / CELL_FILE).read_text()
    assert '"sha256": "' + hashlib.sha256(base.read_bytes()).hexdigest() in record
    with StudyStore.open(folder / "pilot.db", verify=False) as store:
        assert pilot_population(store) == Population(skill_mean=0.4, trust_mean=0.5)
        assert cells[0].responses is not None
        assert pilot_responses(store) == response_model(cells[0].responses, "the cell")
        stored = pilot_population_file(store)
        assert stored is not None and stored["path"].endswith("low.toml") and codes[cells[0].id] == ["P01", "P02"]
    materialise(cells[0], folder, spec)  # written again unchanged: kept


# ---------------------------------------------------------------------------------------------------------
# Calibrations
# ---------------------------------------------------------------------------------------------------------


def _calibration(tmp_path: Path, population: str | None) -> Path:
    key = "" if population is None else f'population = "{population}"\n'
    return _write(tmp_path / "calibration.toml", f'[simulator]\nkind = "pilot"\nprotocol = "{TINY}"\n'
                  f'participants = 2\n{key}[parameters."population.skill_mean"]\nlow = 0.4\nhigh = 0.9\n'
                  '[targets.time_f]\nstatistic = "between_f"\ntask = "pick_and_place"\nmeasure = "time_s"\n'
                  'value = 5.0\n[held_out.sag_time]\nstatistic = "mean"\ntask = "pick_and_place"\n'
                  'treatment = "sag"\nmeasure = "time_s"\nvalue = 50.0\n[budget]\nsimulations = 4\n')


def test_a_calibration_may_name_a_base_population_file_which_changes_its_fingerprint(tmp_path: Path) -> None:
    toy = load_calibration(REPO / "tests" / "calibration" / "files" / "toy.toml")
    assert toy.fingerprint() == TOY_FINGERPRINT and TOY_FINGERPRINT_WHOLE_BUDGET in toy.earlier_fingerprints()
    without = load_calibration(_calibration(tmp_path, None))
    assert without.simulator.population is None
    _write(tmp_path / "low.toml", LOW_SKILL)
    spec = load_calibration(_calibration(tmp_path, "low.toml"))
    base = spec.simulator.population_file()
    assert base is not None and base.population == Population(skill_mean=0.3, trust_mean=0.5)
    assert spec.fingerprint() != without.fingerprint()
    # Its values count, not its comments or its place.
    _write(tmp_path / "low.toml", "# a comment\n" + LOW_SKILL)
    assert load_calibration(tmp_path / "calibration.toml").fingerprint() == spec.fingerprint()


@pytest.mark.parametrize(("kind", "population", "message"), [
    ("sweep", "nope.toml", "sweep.toml: population: expected an existing population file; no file at"),
    ("sweep", "bad.toml", "bad.toml: population.skill_mean: expected a number > 0 and < 1, got 2"),
    ("calibration", "nope.toml",
     "calibration.toml: simulator.population: expected an existing population file; no file at"),
    ("calibration", "bad.toml", "bad.toml: population.skill_mean: expected a number > 0 and < 1, got 2"),
    ("sweep", "", "sweep.toml: population: expected a non-empty string, got ''"),
])
def test_a_base_population_file_that_is_missing_or_bad_is_refused(tmp_path: Path, kind: str, population: str,
                                                                  message: str) -> None:
    _write(tmp_path / "bad.toml", LOW_SKILL.replace("0.3", "2"))
    path = (_sweep if kind == "sweep" else _calibration)(tmp_path, population)
    with pytest.raises(ConfigError, match=message):
        (load_sweep if kind == "sweep" else load_calibration)(path)


def test_a_misspelt_population_key_gets_did_you_mean(tmp_path: Path) -> None:
    path = _sweep(tmp_path, str(HAND_SET))
    _write(path, path.read_text().replace("population =", "populaton ="))
    with pytest.raises(ConfigError, match=r"populaton: expected no such key \(unknown key; did you mean population\?"):
        load_sweep(path)
    path = _calibration(tmp_path, str(HAND_SET))
    _write(path, path.read_text().replace("population =", "populaton ="))
    with pytest.raises(ConfigError, match=r"simulator\.populaton: expected no such key \(unknown key; "
                                          r"did you mean population\?"):
        load_calibration(path)


def test_the_toy_simulator_refuses_a_population_file(tmp_path: Path) -> None:
    text = (REPO / "tests" / "calibration" / "files" / "toy.toml").read_text()
    path = _write(tmp_path / "toy.toml", text.replace('kind = "toy"', f'kind = "toy"\npopulation = "{HAND_SET}"'))
    with pytest.raises(ConfigError, match=r"simulator\.population: expected a key of the pilot simulator only"):
        load_calibration(path)


@pytest.mark.parametrize("base", [None, "low.toml"])
def test_fitted_toml_is_a_population_file_saying_where_it_came_from(tmp_path: Path, base: str | None) -> None:
    _write(tmp_path / "low.toml", LOW_SKILL + RESPONSES)
    spec = load_calibration(_calibration(tmp_path, base))
    samples = np.column_stack([np.linspace(0.5, 0.7, 101)])
    write_fitted(spec, tmp_path, {"population.skill_mean": 0.6}, samples, simulations=4)
    fitted = load_population_file(tmp_path / FITTED_FILE)
    start = Population() if base is None else Population(trust_mean=0.5)
    assert fitted.population == Population(**{**asdict(start), "skill_mean": 0.6})
    assert set(tomllib.loads((tmp_path / FITTED_FILE).read_text())["population"]) == {
        f.name for f in fields(Population)}
    source = dict(fitted.source)
    assert source.pop("date").endswith("+00:00")
    expected = {"kind": "calibration", "calibration": str(spec.path),
                "calibration_sha256": hashlib.sha256(spec.path.read_bytes()).hexdigest(),
                "fitted_targets": 1, "held_out_targets": 1, "fit_seed": 0, "check_seed": 1000, "rounds": 1,
                "simulations": 4, "simulations_run": 4, "posterior_samples": 101, "check_pilots": 10,
                "participants": 2, "protocol": display(TINY), "doc": "docs/calibration.md"}
    if base is not None:
        expected["base_population"] = str(tmp_path / "low.toml")
    assert source == expected
    table = {"noise_sd": 0.8, "items": {"helpfulness": {"weights": {"fight": -0.25}}}}
    assert fitted.responses_table == (None if base is None else table)
    header = (tmp_path / FITTED_FILE).read_text().split("\n\n")[0]
    assert "fitted on 1 targets; 1 held out" in header and all(line.startswith("# ") for line in header.splitlines())


@pytest.mark.slow
def test_a_calibration_simulation_runs_the_base_population_under_its_free_parameters(tmp_path: Path) -> None:
    from study.calibration.simulators import DB_FILE, run_simulation
    from study.pilot import pilot_population, pilot_population_file, pilot_responses
    from study.storage import StudyStore

    base = _write(tmp_path / "low.toml", LOW_SKILL + RESPONSES)
    spec = load_calibration(_calibration(tmp_path, "low.toml"))
    folder = tmp_path / "r1-0000"
    stats = run_simulation(spec.simulator, str(spec.path), {"population.skill_mean": 0.7}, 3, str(folder),
                           [t.mapping() for t in spec.all_targets], True)
    assert len(stats) == 2
    with StudyStore.open(folder / DB_FILE, verify=False) as store:
        assert pilot_population(store) == Population(skill_mean=0.7, trust_mean=0.5)
        assert pilot_responses(store) == response_model(load_population_file(base).responses_table or {}, "low")
        stored = pilot_population_file(store)
        assert stored is not None and stored["sha256"] == hashlib.sha256(base.read_bytes()).hexdigest()


def test_a_field_added_later_is_out_of_the_ids_while_off_and_in_them_when_on() -> None:
    from dataclasses import replace

    from study.simulated.population import FIELDS_LEFT_OUT_AT_DEFAULT, population_identity

    base = Population()
    for name in FIELDS_LEFT_OUT_AT_DEFAULT:
        assert name not in population_identity(base)  # off: the ids and fingerprints of before
        on = replace(base, **{name: 0.5})
        assert population_identity(on)[name] == 0.5  # on: another cell, another run
    assert set(population_identity(base)) == {f.name for f in fields(Population)} - set(FIELDS_LEFT_OUT_AT_DEFAULT)
