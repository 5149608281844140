"""The calibration file: the paper's file loads with its fit and held-out targets apart; every mistake is one
ConfigError line naming the file and key (with "did you mean" for a near miss), before anything runs; a run's
folder takes only its own calibration."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from study.calibration.responses import likert_cells
from study.calibration.spec import load_calibration
from study.calibration.state import CalibrationState
from study.errors import ConfigError, UserError

REPO = Path(__file__).resolve().parents[2]
TOY = Path(__file__).parent / "files" / "toy.toml"
PAPER = REPO / "protocols" / "calibrations" / "paper.toml"


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = TOY.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_the_paper_file_holds_the_fit_targets_and_keeps_deceptive_grasping_held_out() -> None:
    spec = load_calibration(PAPER)
    fit_tasks = {t.keys.get("task") for t in spec.targets}
    assert "deceptive_grasping" not in fit_tasks and {"pick_and_place", "shelving"} <= fit_tasks
    assert spec.held_out and all(t.fitted_by == "held_out" for t in spec.held_out)
    assert {t.keys.get("task") for t in spec.held_out} - {None} == {"deceptive_grasping"}
    assert any(t.statistic == "always_preferred_mean" for t in spec.held_out)  # the three who kept Teleop
    # Table I's shelving rows with their standard errors go to the response fit; the other answer targets (no
    # item significant in pick and place, VOSA preferred in shelving) are judged on the re-answered pilots; the
    # population's fit takes the behaviour targets alone.
    likert = likert_cells(spec)
    assert len(likert) == 21 and all(c.se is not None and c.task == "shelving" for c in likert)
    assert {t.statistic for t in spec.response_targets} == {"mean", "significant_items", "preference_share"}
    assert all(t.answers for t in spec.response_targets)
    assert not any(t.answers for t in spec.population_targets)
    assert {t.statistic for t in spec.population_targets} >= {"between_f", "mean", "failures", "mode_switch_share"}
    values = {t.id: t.value for t in spec.targets}
    assert values["pp_time_f"] == 5.14 and values["sh_input_f"] == 106.36 and values["mode_switch"] == 0.174
    assert all(p.name.startswith("population.") for p in spec.parameters)


@pytest.mark.parametrize(("old", "new", "message"), [
    ('statistic = "between_f"', 'statistic = "between_ff"', "targets.pp_time_f.statistic: expected a statistic "
                                                             "(did you mean between_f?"),
    ('task = "pick_and_place"', 'task = "pick_and_plase"', "targets.pp_time_f.task: expected a task of the "
                                                            "simulator (did you mean pick_and_place?"),
    ('treatment = "sag"', 'treatment = "sga"', "targets.sag_time.treatment: expected a treatment"),
    ('measure = "time_s"', 'measure = "time"', "targets.pp_time_f.measure: expected a measure"),
    ("value = 9.3708", 'value = "high"', "targets.pp_time_f.value: expected a number"),
    ("value = 9.3708", "valeu = 9.3708",
     "targets.pp_time_f.valeu: expected no such key (unknown key; did you mean value?)"),
    ('reference = "teleop"', 'reference = "vosa"', "targets.vosa_vs_teleop_pct.reference: expected a treatment "
                                                   "other than vosa"),
    ('[held_out.vosa_preferred]\nstatistic = "preference_share"\ntask = "shelving"',
     '[held_out.vosa_preferred]\nstatistic = "preference_share"\ntask = "shelving"\nmeasure = "time_s"',
     "held_out.vosa_preferred.measure: expected no key of the statistic preference_share"),
    ('[parameters."population.time_log_sd"]', '[parameters."population.time_logsd"]',
     'parameters.population.time_logsd: expected a free parameter of the simulator (did you mean '
     'population.time_log_sd?'),
    ("high = 0.6", "high = 1.5", "parameters.population.assist_gain.high: expected a number inside "
                                 "population.assist_gain's range (0, 1)"),
    ("high = 0.6", "high = 0.005", "parameters.population.assist_gain.high: expected a number above low"),
    ('kind = "toy"', 'kind = "pilott"', "simulator.kind: expected a simulator kind (did you mean pilot?"),
    ("rounds = 1", "rounds = 0", "budget.rounds: expected an integer >= 1"),
    ("simulations = 300", "simulation = 300", "budget.simulation: expected no such key"),
    ("check = 1000", "check = 0", "seeds.check: expected seeds that do not include the fit seed 0"),
    ("[held_out.vosa_preferred]", "[held_out.pp_time_f]", "held_out.pp_time_f: expected an id not used by a fit "
                                                          "target"),
    ("[seeds]", "[response_fit]\nfolds = 1\n\n[seeds]", "response_fit.folds: expected an integer from 2 to "
                                                          "check_pilots (10)"),
    ("[seeds]", "[response_fit]\nfolds = 11\n\n[seeds]", "response_fit.folds: expected an integer from 2 to "
                                                           "check_pilots (10)"),
    ("[seeds]", "[response_fit]\nfolds = 2.5\n\n[seeds]", "response_fit.folds: expected an integer from 2"),
    ("[seeds]", "[response_fit]\nfolds = true\n\n[seeds]", "response_fit.folds: expected an integer from 2"),
    ("[seeds]", "[response_fit]\nfold = 5\n\n[seeds]", "response_fit.fold: expected no such key"),
    ("[seeds]", "[response_fit]\nprior_sd = 0\n\n[seeds]", "response_fit.prior_sd: expected a number > 0 and "
                                                            "<= 10: probit units of the response fit's prior"),
    ("[seeds]", "[response_fit]\nprior_sd = 11\n\n[seeds]", "response_fit.prior_sd: expected a number > 0"),
    ("[seeds]", "[response_fit]\nprior_sd = \"wide\"\n\n[seeds]", "response_fit.prior_sd: expected a number > 0"),
    ("[seeds]", "[response_fit]\nprior_sd = true\n\n[seeds]", "response_fit.prior_sd: expected a number > 0"),
])
def test_a_mistake_is_one_line_naming_the_key(tmp_path: Path, old: str, new: str, message: str) -> None:
    with pytest.raises(ConfigError) as caught:
        load_calibration(_variant(tmp_path, old, new))
    text = str(caught.value)
    assert "\n" not in text and "bad.toml: " in text
    assert message in text, text


def test_a_pilot_protocol_must_exist_and_its_names_are_the_protocols(tmp_path: Path) -> None:
    path = tmp_path / "pilot.toml"
    # The paper's file with its base population named absolutely, so that only the protocol is missing.
    paper = PAPER.read_text().replace('population = "../populations/uncalibrated.toml"',
                                      f'population = "{REPO / "protocols" / "populations" / "uncalibrated.toml"}"')
    body = paper.replace('protocol = "../paper.toml"', 'protocol = "missing.toml"')
    path.write_text(body)
    with pytest.raises(ConfigError, match=r"simulator\.protocol: expected an existing protocol file"):
        load_calibration(path)
    path.write_text(paper.replace('protocol = "../paper.toml"',
                                              f'protocol = "{REPO / "protocols" / "pilot-short.toml"}"'))
    with pytest.raises(ConfigError, match=r"targets\.sh_time_f\.task: expected a task of the simulator"):
        load_calibration(path)  # pilot-short has no shelving task


def test_the_command_refuses_a_bad_file_in_one_line_before_anything_is_written(tmp_path: Path) -> None:
    bad = _variant(tmp_path, 'statistic = "between_f"', 'statistic = "between_ff"')
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "study", "calibrate", str(bad), "--out", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "did you mean between_f?" in lines[0], proc.stderr
    assert not out.exists()


def test_a_run_folder_takes_only_its_own_calibration(tmp_path: Path) -> None:
    spec = load_calibration(TOY)
    out = tmp_path / "run"
    CalibrationState.open(out, spec.fingerprint(), spec.source).close()
    CalibrationState.open(out, spec.fingerprint(), spec.source).close()  # the same calibration: resumed
    other = load_calibration(_variant(tmp_path, "simulations = 300", "simulations = 301"))
    with pytest.raises(UserError, match="holds a run of another calibration"):
        CalibrationState.open(out, other.fingerprint(), other.source)
    # A comment or the layout changes nothing that decides the results: the same run.
    commented = tmp_path / "commented.toml"
    commented.write_text("# a note\n" + TOY.read_text())
    assert load_calibration(commented).fingerprint() == spec.fingerprint()
    # The cross-fitting's folds decide only the report, written anew by every run from the stored check pilots:
    # a folder from before the key resumes, and another fold count reports the same run again.
    assert spec.response_folds == 2
    folded = load_calibration(_variant(tmp_path, "[seeds]", "[response_fit]\nfolds = 5\n\n[seeds]"))
    assert folded.response_folds == 5 and folded.fingerprint() == spec.fingerprint()
    CalibrationState.open(out, folded.fingerprint(), folded.source).close()
    # So does the response fit's prior: the same stored pilots, another fit of their answers.
    assert spec.response_prior_sd == 1.0
    widened = load_calibration(_variant(tmp_path, "[seeds]", "[response_fit]\nprior_sd = 2.5\n\n[seeds]"))
    assert widened.response_prior_sd == 2.5 and widened.fingerprint() == spec.fingerprint()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match=r"holds files but no calibration\.db"):
        CalibrationState.open(busy, spec.fingerprint(), spec.source)


def test_the_response_fit_never_takes_a_held_out_target(tmp_path: Path) -> None:
    # A held-out Likert cell of the very cell a fit target names, and one of a cell no fit target names: the
    # response fit's cells are the [targets.*] Likert means alone.
    source = Path(__file__).parent / "files" / "pilot_short.toml"
    text = source.read_text().replace('protocol = "../../../protocols/pilot-short.toml"',
                                      f'protocol = "{(REPO / "protocols" / "pilot-short.toml").as_posix()}"')
    text += """
[held_out.helpfulness_sag_again]
statistic = "mean"
task = "pick_and_place"
treatment = "sag"
measure = "helpfulness"
value = 1.0
se = 0.1

[held_out.frustration_vosa]
statistic = "mean"
task = "pick_and_place"
treatment = "vosa"
measure = "frustration"
value = 6.5
"""
    path = tmp_path / "held.toml"
    path.write_text(text)
    spec = load_calibration(path)
    held = {t.id for t in spec.held_out}
    assert {"helpfulness_sag_again", "frustration_vosa"} <= held
    assert all(t.answers and t.fitted_by == "held_out" for t in spec.held_out)
    assert not held & {t.id for t in spec.response_targets}
    cells = likert_cells(spec)
    assert [(c.task, c.treatment, c.item, c.mean, c.se) for c in cells] == [
        ("pick_and_place", "sag", "helpfulness", 5.0, 0.3)]


def _paper_variant(tmp_path: Path, old: str, new: str) -> Path:
    """The paper's file with its protocol and base population named absolutely, one line changed."""
    text = PAPER.read_text().replace('population = "../populations/uncalibrated.toml"',
                                     f'population = "{REPO / "protocols" / "populations" / "uncalibrated.toml"}"')
    text = text.replace('protocol = "../paper.toml"', f'protocol = "{REPO / "protocols" / "paper.toml"}"')
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_the_world_settings_are_a_pilot_simulator_key_that_decides_the_run(tmp_path: Path) -> None:
    paper = load_calibration(PAPER)
    assert paper.simulator.world_settings == "fast"  # the world the paper's calibration ran in
    line = 'world_settings = "fast"'
    unsaid = load_calibration(_paper_variant(tmp_path, line, "")).fingerprint()
    assert load_calibration(_paper_variant(tmp_path, line, "")).simulator.world_settings == "full"  # the default
    assert load_calibration(_paper_variant(tmp_path, line, line)).fingerprint() != unsaid  # FAST is another run
    # "full" said is "full" unsaid, left out of the fingerprint: a run folder from before the key resumes.
    said = load_calibration(_paper_variant(tmp_path, line, 'world_settings = "full"'))
    assert said.simulator.world_settings == "full" and said.fingerprint() == unsaid
    with pytest.raises(ConfigError) as caught:
        load_calibration(_paper_variant(tmp_path, line, 'world_settings = "fats"'))
    assert "simulator.world_settings: expected a world settings preset (did you mean fast? one of fast, full)" in str(
        caught.value) and "\n" not in str(caught.value)
    with pytest.raises(ConfigError, match=r"simulator\.world_settings: expected a key of the pilot simulator only "
                                          r"\(the toy has no world\)"):
        load_calibration(_variant(tmp_path, 'kind = "toy"', 'kind = "toy"\nworld_settings = "fast"'))


def test_a_presets_values_decide_the_run_so_a_folder_of_its_earlier_values_is_refused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dataclasses import replace

    import study.worlds.sim_settings as sim_settings

    spec = load_calibration(PAPER)  # world_settings = "fast"
    now = spec.fingerprint()
    # FAST with other values is another world: another fingerprint.
    monkeypatch.setitem(sim_settings.PRESETS, "fast", replace(sim_settings.FAST, contact_margin_m=0.01))
    assert load_calibration(PAPER).fingerprint() != now
    monkeypatch.undo()
    # FULL (c397e18's world) keeps the fingerprint it always had: no values in it.
    line = 'world_settings = "fast"'
    full = load_calibration(_paper_variant(tmp_path, line, 'world_settings = "full"'))
    assert full.other_world_fingerprints() == {}
    # A folder stored before the values were in the hash (FAST's values of then) is refused, in one error line of
    # the command, with why; nothing in it is touched.
    before = spec.other_world_fingerprints()
    assert len(before) == 4 and now not in before and not set(before) & set(spec.earlier_fingerprints())
    out = tmp_path / "run"
    CalibrationState.open(out, next(iter(before)), spec.source).close()  # as the earlier code stored it
    stamp = (out / "calibration.db").stat().st_mtime_ns
    proc = subprocess.run([sys.executable, "-m", "study", "calibrate", str(PAPER), "--out", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]  # after the run's header
    assert len(lines) == 1 and "whose results this code would not give" in lines[0], proc.stderr
    assert "'fast' world settings as they were before" in lines[0] and "use a new folder" in lines[0]
    assert (out / "calibration.db").stat().st_mtime_ns == stamp
    assert sorted(p.name for p in out.iterdir()) == ["calibration.db"]


def test_a_run_folder_follows_its_checkout_when_it_is_moved(tmp_path: Path) -> None:
    import shutil

    specs = []
    for place in ("here", "elsewhere"):
        shutil.copytree(REPO / "protocols", tmp_path / place / "protocols")
        specs.append(load_calibration(tmp_path / place / "protocols" / "calibrations" / "paper.toml"))
    here, elsewhere = specs
    assert here.fingerprint() == elsewhere.fingerprint()  # the same files, named from the calibration file
    out = tmp_path / "here" / "run"
    CalibrationState.open(out, here.fingerprint(), here.source).close()
    shutil.move(out, tmp_path / "elsewhere" / "run")
    CalibrationState.open(tmp_path / "elsewhere" / "run", elsewhere.fingerprint(), elsewhere.source).close()


@pytest.mark.parametrize("which", ["absolute protocol", "whole budget", "absolute protocol, whole budget"])
def test_a_folder_from_the_code_of_earlier_fingerprints_resumes(tmp_path: Path, which: str) -> None:
    # The code fingerprinted the protocol's absolute path, then its path from the file; and, until a run could be
    # given more rounds, the whole budget.
    spec = load_calibration(PAPER)
    earlier = dict(zip(["absolute protocol", "whole budget", "absolute protocol, whole budget"],
                       spec.earlier_fingerprints(), strict=True))[which]
    assert earlier != spec.fingerprint() and len(set(spec.earlier_fingerprints())) == 3
    out = tmp_path / "run"
    CalibrationState.open(out, earlier, spec.source).close()  # as the earlier code stored it
    CalibrationState.open(out, spec.fingerprint(), spec.source, spec.earlier_fingerprints()).close()
    CalibrationState.open(out, spec.fingerprint(), spec.source).close()  # now stored as today's
    with pytest.raises(UserError, match="holds a run of another calibration"):
        CalibrationState.open(out, earlier, spec.source)


def test_the_rounds_and_check_pilots_are_out_of_the_fingerprint_the_rest_of_the_budget_in(tmp_path: Path) -> None:
    def fingerprint(line: str, other: str) -> str:
        return load_calibration(_paper_variant(tmp_path, line, other)).fingerprint()

    rounds = re.search(r"^rounds = \d+$", PAPER.read_text(), re.MULTILINE)
    assert rounds is not None
    for line, other in ((rounds.group(0), "rounds = 7"), ("check_pilots = 10", "check_pilots = 30")):
        assert fingerprint(line, other) == fingerprint(line, line)
    for line, other in (("simulations = 20", "simulations = 21"), ("max_epochs = 300", "max_epochs = 200"),
                        ("posterior_samples = 2000", "posterior_samples = 1000")):
        assert fingerprint(line, other) != fingerprint(line, line)


def test_the_shipped_fitted_population_names_the_calibration_file_as_it_is() -> None:
    # Its [source] is the provenance a lab reads: a calibration file edited after the run breaks it.
    import hashlib
    import tomllib

    source = tomllib.loads((REPO / "protocols" / "populations" / "paper.toml").read_text())["source"]
    assert source["calibration"] == "protocols/calibrations/paper.toml"
    assert source["calibration_sha256"] == hashlib.sha256(PAPER.read_bytes()).hexdigest()


def test_a_calibrations_wall_time_adds_up_over_its_runs(tmp_path: Path) -> None:
    # The report names the calibration's wall time over all its runs, not only the last (a resumed run that only
    # rewrites the report takes seconds of a run that took an hour).
    spec = load_calibration(TOY)
    state = CalibrationState.open(tmp_path / "run", spec.fingerprint(), spec.source)
    assert state.add_wall_s(3000.0) == 3000.0
    state.close()
    state = CalibrationState.open(tmp_path / "run", spec.fingerprint(), spec.source)
    assert state.add_wall_s(30.0) == 3030.0
    state.close()


def test_the_report_gives_the_wall_time_of_all_runs_and_of_the_last(tmp_path: Path) -> None:
    from study.calibration.runner import run_calibration
    from tests.calibration.inline import InlineBackend

    path = tmp_path / "toy.toml"
    path.write_text(TOY.read_text().replace("simulations = 300", "simulations = 40"))
    out = tmp_path / "run"
    run_calibration(path, out, backend=InlineBackend())
    first = (out / "calibration.md").read_text()
    state = CalibrationState.open(out, load_calibration(path).fingerprint(), str(path))
    state.add_wall_s(3600.0)  # as if the first run had taken an hour more
    state.close()
    run_calibration(path, out, backend=InlineBackend())
    header = (out / "calibration.md").read_text().splitlines()[2]
    assert "min of wall time in all its runs" in first
    total, last = (float(v) for v in re.findall(r"([0-9.]+) min", header))
    assert total >= 60.0 and last < 1.0
