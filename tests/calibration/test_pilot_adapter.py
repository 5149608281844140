"""The simulator adapter for the real simulated participants, end to end once: a parameter vector and a seed
run a pilot of protocols/pilot-short.toml (2 participants) exactly as a sweep cell of those values runs, and
every target's statistic equals what the analysis (and study.mode_switching) compute from its database; the
response fit reads the features stored with its answers, writes the [responses] table a pilot reads, never takes
a held-out target, and the report's answer targets are those of the pilots re-answered, each by a model fitted
on the other check pilots (cross-fitting)."""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from analysis.pipeline import run_analysis
from study.calibration.reanswer import reanswer, with_answers
from study.calibration.simulators import DB_FILE, run_simulation
from study.calibration.spec import CalibrationSpec, load_calibration
from study.calibration.statistics import PilotTables, compute
from study.mode_switching import mode_switch_share
from study.pilot import check_pilot_database, pilot_population
from study.responses import HAND_SET_RESPONSES, ResponseModel
from study.storage import StudyStore

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
FILE = Path(__file__).parent / "files" / "pilot_short.toml"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[float]]:
    spec = load_calibration(FILE)
    folder = tmp_path_factory.mktemp("sim") / "r1-0000"
    stats = run_simulation(spec.simulator, str(spec.path), {"population.skill_mean": 0.7}, 3, str(folder),
                           [t.mapping() for t in spec.all_targets], True)
    return folder, stats


def test_a_simulation_is_a_sweep_cell_of_its_values_and_a_sound_pilot(simulated: tuple[Path, list[float]]) -> None:
    folder, _ = simulated
    db = folder / DB_FILE
    assert check_pilot_database(db) == []
    with StudyStore.open(db, verify=False) as store:
        population = pilot_population(store)
        assert population.skill_mean == 0.7 and len(store.participants()) == 2
    cell = json.loads((folder / "cell.json").read_text())
    assert cell["settings"] == {"population.skill_mean": 0.7} and cell["seed"] == 3
    assert (folder / "protocol.toml").is_file() and (folder / "scenes").is_dir()


def test_every_statistic_is_the_analysis_own(simulated: tuple[Path, list[float]], tmp_path: Path) -> None:
    folder, stats = simulated
    spec = load_calibration(FILE)
    got = {t.id: v for t, v in zip(spec.all_targets, stats, strict=True)}
    db = folder / DB_FILE
    _, results, _ = run_analysis(db, tmp_path / "analysis")
    time_entry = results.entry("pick_and_place", "time_s")
    assert got["time_f"] == pytest.approx(time_entry.record["between_anova"]["F"])
    sag = next(t for t in time_entry.record["treatments"] if t["treatment"] == "sag")
    assert got["sag_time"] == pytest.approx(sag["mean"])
    pair = time_entry.pair("vosa", "teleop")
    assert pair is not None and got["vosa_vs_teleop_p"] == pytest.approx(pair["p"])
    help_entry = results.entry("pick_and_place", "helpfulness")
    help_sag = next(t for t in help_entry.record["treatments"] if t["treatment"] == "sag")
    assert got["helpfulness_sag"] == pytest.approx(help_sag["mean"])
    significant = sum(1 for item in ("helpfulness", "frustration")
                      if (e := results.entry("pick_and_place", item)) is not None and e.record["rm_anova"]
                      and e.record["rm_anova"]["p"] < 0.05)
    assert got["items"] == significant
    assert got["switching"] == pytest.approx(mode_switch_share(db).share) and got["switching"] > 0
    conn = sqlite3.connect(db)
    failures = conn.execute("SELECT count(*) FROM attempts WHERE block = 'task' AND task = 'pick_and_place' AND "
                            "treatment = 'sag' AND outcome = 'failure'").fetchone()[0]
    chose = [row[0] for row in conn.execute("SELECT treatment FROM preferences WHERE task = 'pick_and_place'")]
    conn.close()
    assert got["sag_failures"] == failures
    assert got["vosa_preferred"] == pytest.approx(sum(c == "vosa" for c in chose) / len(chose))
    assert math.isnan(got["loyal_help"]) or 1.0 <= got["loyal_help"] <= 7.0


def test_the_response_fit_reads_the_answers_features(simulated: tuple[Path, list[float]], tmp_path: Path) -> None:
    folder, _ = simulated
    out = tmp_path / "responses.toml"
    proc = subprocess.run([sys.executable, "-m", "study", "fit-responses", str(FILE), str(folder / DB_FILE),
                           "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "helpfulness: 1 cell(s)" in proc.stdout
    model = ResponseModel.from_mapping(tomllib.loads(out.read_text())["responses"], str(out))
    assert model.items["helpfulness"] != HAND_SET_RESPONSES.items["helpfulness"]  # fitted
    assert model.items["frustration"] == HAND_SET_RESPONSES.items["frustration"]  # no target: the prior


def test_the_report_fits_the_response_model_on_the_check_pilots_answers(
    simulated: tuple[Path, list[float]], tmp_path: Path,
) -> None:
    from study.calibration.report import write_report
    from study.calibration.runner import check_folder

    folder, stats = simulated
    spec = load_calibration(FILE)
    out = tmp_path / "run"
    for i in range(spec.budget.check_pilots):  # the one simulated pilot stands in for each check pilot
        check_folder(out, i).mkdir(parents=True)
        shutil.copyfile(folder / DB_FILE, check_folder(out, i) / DB_FILE)
    # The answer targets' columns as the workers would give them, marked: the report must replace each.
    marked = [-1.0 if t.answers else v for t, v in zip(spec.all_targets, stats, strict=True)]
    checks = np.array([marked] * spec.budget.check_pilots)
    samples = np.full((100, 1), 0.7)
    files = write_report(spec, out, samples, {"population.skill_mean": 0.7}, checks, 4, 60.0)
    report = (out / "calibration.md").read_text()
    assert "## Response model" in report
    row = next(line for line in report.splitlines() if line.startswith("| helpfulness | pick_and_place | sag |"))
    assert "| 5.00 |" in row
    (fit,) = files.responses
    assert fit.item == "helpfulness" and fit.cells[0][:3] == ("pick_and_place", "sag", 5.0)
    written = ResponseModel.from_mapping(tomllib.loads((out / "responses.toml").read_text())["responses"], "r")
    assert written == files.model and written.items["helpfulness"] != HAND_SET_RESPONSES.items["helpfulness"]
    line = next(line for line in report.splitlines() if line.startswith("| `helpfulness_sag` |"))
    assert "fitted (responses)" in line
    # Every answer target is computed on the check pilot re-answered by its fold's model (fitted on the other
    # pilot, not the full fit the files keep: the next test spies on which fit answers which pilot); the others
    # as run.
    assert len(files.answered_by) == 2 and files.answered_by[0] is not files.model
    tables = with_answers(PilotTables.from_database(folder / DB_FILE),
                          reanswer(folder / DB_FILE, files.answered_by[0]), ("helpfulness", "frustration"))
    for j, target in enumerate(spec.all_targets):
        expected = compute(target.statistic, target.mapping(), tables) if target.answers else stats[j]
        assert files.checks[0, j] == pytest.approx(expected, nan_ok=True), target.id
    assert sum(t.answers for t in spec.all_targets) == 4  # items, vosa_preferred, helpfulness_sag, loyal_help


def test_the_response_fit_is_the_same_whatever_the_held_out_targets_say(
    simulated: tuple[Path, list[float]], tmp_path: Path,
) -> None:
    from study.calibration.report import write_report
    from study.calibration.runner import check_folder

    folder, stats = simulated
    texts = []
    for value in ("4.0", "1.5"):
        source = FILE.read_text().replace('protocol = "../../../protocols/pilot-short.toml"',
                                          f'protocol = "{(REPO / "protocols" / "pilot-short.toml").as_posix()}"')
        source += f"\n[held_out.help_vosa]\nstatistic = \"mean\"\ntask = \"pick_and_place\"\ntreatment = " \
                  f"\"sag\"\nmeasure = \"helpfulness\"\nvalue = {value}\nse = 0.1\n"
        path = tmp_path / f"held-{value}.toml"
        path.write_text(source)
        spec = load_calibration(path)
        out = tmp_path / f"run-{value}"
        for i in range(spec.budget.check_pilots):
            check_folder(out, i).mkdir(parents=True)
            shutil.copyfile(folder / DB_FILE, check_folder(out, i) / DB_FILE)
        checks = np.array([[*stats, math.nan]] * spec.budget.check_pilots)
        write_report(spec, out, np.full((100, 1), 0.7), {"population.skill_mean": 0.7}, checks, 4, 60.0)
        texts.append("\n".join(line for line in (out / "responses.toml").read_text().splitlines()
                               if not line.startswith("# Fitted by")))
    assert texts[0] == texts[1]


def test_no_check_pilot_in_the_report_is_answered_by_a_model_fitted_on_it(
    simulated: tuple[Path, list[float]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    import dataclasses

    import study.calibration.reanswer as reanswer_module
    from study.calibration import report
    from study.calibration.runner import check_folder

    folder, stats = simulated
    spec = load_calibration(FILE)
    out = tmp_path / "run"
    dbs = [check_folder(out, i) / DB_FILE for i in range(spec.budget.check_pilots)]
    for db in dbs:
        db.parent.mkdir(parents=True)
        shutil.copyfile(folder / DB_FILE, db)
    real_fit, real_reanswer = report.fit_response_model, reanswer_module.reanswer
    models: list[ResponseModel] = []  # kept alive, so that no two fits' models share an id
    fitted_on: dict[int, list[Path]] = {}
    answered: list[tuple[Path, int]] = []

    def spy_fit(spec: CalibrationSpec, train: list[Path]) -> tuple[object, ResponseModel]:
        fits, model = real_fit(spec, train)
        model = dataclasses.replace(model)  # its own object, even where two fits agree
        models.append(model)
        fitted_on[id(model)] = [Path(db) for db in train]
        return fits, model

    def spy_reanswer(db: Path, model: ResponseModel, seed: int | None = None) -> object:
        answered.append((Path(db), id(model)))
        return real_reanswer(db, model, seed)

    monkeypatch.setattr(report, "fit_response_model", spy_fit)
    monkeypatch.setattr(reanswer_module, "reanswer", spy_reanswer)
    checks = np.array([stats] * spec.budget.check_pilots)
    files = report.write_report(spec, out, np.full((100, 1), 0.7), {"population.skill_mean": 0.7}, checks, 4, 60.0)
    # The files keep the fit on every check pilot; it answers none of them in the report.
    assert fitted_on[id(files.model)] == dbs
    assert sorted(db for db, _ in answered) == sorted(dbs)  # each pilot re-answered once
    for db, model_id in answered:
        assert db not in fitted_on[model_id], db
        assert model_id != id(files.model)
    assert [id(m) for m in files.answered_by] == [model_id for _, model_id in answered]


def test_a_simulated_pilot_runs_in_the_world_settings_of_the_calibration_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    import study.pilot
    from study.calibration.simulators import run_pilot_simulation
    from study.worlds.sim_settings import FAST, SETTINGS_ENV

    spec = load_calibration(FILE)
    simulator = dataclasses.replace(spec.simulator, world_settings="fast")
    monkeypatch.setenv(SETTINGS_ENV, "full")  # the worker's own environment says otherwise
    asked: list[object] = []

    class Prepared(Exception):
        pass

    def prepare(*args: object, **kwargs: object) -> list[str]:
        asked.append(kwargs.get("world"))
        raise Prepared

    monkeypatch.setattr(study.pilot, "prepare_pilot", prepare)
    with pytest.raises(Prepared):
        run_pilot_simulation(simulator, spec.path, {"population.skill_mean": 0.7}, 3, tmp_path / "r1-0000")
    assert asked == [FAST]
