"""Adding a questionnaire item is an edit of the protocol alone: one item added to a copy of
protocols/paper.toml reaches the terminal survey (asked, stored), the simulated participants' answers (in its
direction), the export (codebook, data), the analysis (tests, Table I, direction) and the report, with no
change anywhere else."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from analysis.cli import main as analysis_main
from analysis.data import load_source
from analysis.items import vocabulary_from_file
from analysis.pipeline import run_analysis
from analysis.synthetic import generate_study
from study.export import export_study, table_file_name
from study.pilot import SimulatedParticipant
from study.protocol import Questionnaire, load_protocol
from study.responses import TreatmentExperience, answer_items, draw_style, features, latent_scores
from study.session import AutoExperimenter, run_session
from study.storage import StudyStore
from study.survey import TerminalIO, ask_questionnaire
from tests.study_run.helpers import fake_session_kwargs

REPO = Path(__file__).resolve().parents[2]
WORKLOAD = """
[questionnaire.items.workload]
text = "How much mental effort did the task take?"
anchors = ["Very little", "A great deal"]
better = "lower"
label = "Workload"
"""
PARTICIPANTS = 6
pytestmark = pytest.mark.slow  # six whole sessions (fake world), an export and three analyses: about 20 s


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A copy of the shipped protocols with the workload item added, six simulated participants run through
    the real session runner (fake world), and the export."""
    tmp = tmp_path_factory.mktemp("new-item")
    shutil.copytree(REPO / "protocols", tmp / "protocols")
    path = tmp / "protocols" / "paper.toml"
    text = path.read_text(encoding="utf-8")
    assert text.count("\n[preference]") == 1
    path.write_text(text.replace("\n[preference]", WORKLOAD + "\n[preference]"), encoding="utf-8")
    db = tmp / "vosapaper.db"
    with StudyStore.create(db, load_protocol(path)) as store:
        for _ in range(PARTICIPANTS):
            code = store.enroll(simulated=True).code
            run_session(store, code, io=TerminalIO(io.StringIO(""), io.StringIO()), experimenter=AutoExperimenter(),
                        participant=SimulatedParticipant(store, code, 0), **fake_session_kwargs())
    export = export_study(db, tmp / "export")
    return {"protocol": path, "db": db, "export": export, "tmp": tmp}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_the_survey_asks_it_on_the_scale_and_the_session_stores_it(study: dict[str, Path]) -> None:
    questionnaire = load_protocol(study["protocol"]).questionnaire
    assert questionnaire.item_ids[-1] == "workload" and not questionnaire.item("workload").higher_is_better
    out = io.StringIO()
    answers = ask_questionnaire(TerminalIO(io.StringIO("4\n" * 7 + "9\n2\ny\n"), out), questionnaire, "Treatment I")
    assert answers["workload"] == 2
    shown = out.getvalue()
    assert "question 8 of 8:\n  How much mental effort did the task take?" in shown
    assert "1 = Very little   ...   7 = A great deal" in shown and "please type one whole number from 1 to 7" in shown
    with StudyStore.open(study["db"], verify=False) as store:
        stored = [a for a in store.answers() if a.item == "workload"]
    assert len(stored) == PARTICIPANTS * 3 * 3 and all(1 <= a.value <= 7 for a in stored)


def test_simulated_participants_answer_it_in_its_direction(study: dict[str, Path]) -> None:
    questionnaire = load_protocol(study["protocol"]).questionnaire
    good = TreatmentExperience(60.0, 1, 0, True, 0.3, 0.0, 0.6, 0.9, 1.0, 0.95)
    bad = TreatmentExperience(250.0, 3, 3, False, 0.9, 0.4, 0.0, 0.8, 0.0, 0.1)
    higher = Questionnaire((*questionnaire.items[:-1],
                            dataclasses.replace(questionnaire.item("workload"), higher_is_better=True)))
    total = {"good": 0, "bad": 0, "good_if_higher": 0}
    for k in range(12):
        style = draw_style(1, f"P{k:02d}")
        for name, exp, asked in (("good", good, questionnaire), ("bad", bad, questionnaire),
                                 ("good_if_higher", good, higher)):
            total[name] += answer_items(latent_scores(features(exp, None)), style, asked, "t/vosa")["workload"]
    # Lower is better: a good experience is rated low; the same item marked higher-is-better is rated high.
    assert total["good"] < total["bad"] - 12 * 2
    assert total["good_if_higher"] > total["good"] + 12 * 2


def test_the_export_describes_and_holds_it(study: dict[str, Path]) -> None:
    book = _rows(study["export"] / "codebook.csv")
    described = [r for r in book if r["description"].startswith(("measure = workload:", "item = workload:"))]
    assert {r["table"] for r in described} == {"measures", "answers"}
    for r in described:
        assert r["column"] == "value" and r["unit"] == "scale point 1-7"
        assert '"How much mental effort did the task take?" (1 = Very little, 7 = A great deal)' in r["description"]
        assert "lower is better" in r["description"] and "'Workload'" in r["description"]
    data = study["export"] / "data"
    measures = [r for r in _rows(data / table_file_name("vosapaper", "measures")) if r["measure"] == "workload"]
    assert len(measures) == PARTICIPANTS * 9 and {r["counted"] for r in measures} == {"true"}
    answers = [r for r in _rows(data / table_file_name("vosapaper", "answers")) if r["item"] == "workload"]
    assert len(answers) == PARTICIPANTS * 9 and {r["higher_is_better"] for r in answers} == {"false"}


@pytest.mark.parametrize("source", ["export", "db"])
def test_the_analysis_and_the_report_carry_it(study: dict[str, Path], source: str) -> None:
    out = study["tmp"] / f"analysis-{source}"
    _, results, _ = run_analysis(study[source], out)
    assert results.data.vocabulary.likert_keys[-1] == "workload"
    records = [r for r in json.loads((out / "results.json").read_text())["results"] if r["measure"] == "workload"]
    assert [r["task"] for r in records] == ["pick_and_place", "deceptive_grasping", "shelving"]
    for r in records:
        assert r["direction"] == "lower is better" and r["n"] == PARTICIPANTS
        assert r["rm_anova"] is not None and len(r["posthoc"]) == 3 and r["noninferiority"] is not None
        # Like the other Likert items: Friedman and pairwise Wilcoxon.
        assert r["friedman"] is not None and len(r["wilcoxon"]) == 3
    table = pd.read_csv(out / "table1.csv")
    workload = table[table["item"] == "workload"]
    assert len(workload) == 9
    for _, cell in workload.groupby("task"):
        assert set(cell.loc[cell["best"], "mean"]) == {cell["mean"].min()}  # its direction picks the best
    assert "| Workload (↓) |" in (out / "table1.md").read_text()
    assert r"Workload ($\downarrow$)" in (out / "table1.tex").read_text()
    report = (out / "report.md").read_text()
    assert "| pick_and_place | workload |" in report and 'workload ("Workload", lower is better)' in report
    assert "lower is better for time_s, input_magnitude, input_integral_s, frustration, workload" in report


def test_a_bare_csv_is_read_with_the_protocol_it_names(study: dict[str, Path], capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    vocabulary = vocabulary_from_file(study["protocol"])
    measures, _ = generate_study(12, 3, vocabulary)
    csv_path = study["tmp"] / "other-lab.csv"
    measures.to_csv(csv_path, index=False)
    # Generated answers follow the item's direction: SAG, bad in deceptive grasping, is rated most effortful.
    dg = measures[(measures["measure"] == "workload") & (measures["task"] == "deceptive_grasping")]
    means = dg.assign(value=dg["value"].astype(int)).groupby("treatment")["value"].mean()
    assert means.idxmax() == "SAG"
    # Without a protocol the paper's items are used, and the new one is left out with a note.
    assert "workload" in load_source(csv_path).ignored_measures
    named = load_source(csv_path, protocol=study["protocol"])
    assert "workload" in named.measure_keys and named.vocabulary.measure("workload").lower_is_better
    out = study["tmp"] / "analysis-csv"
    with pytest.raises(SystemExit) as end:
        analysis_main([str(csv_path), "--out", str(out), "--protocol", str(study["protocol"])])
    assert end.value.code == 0
    assert "| Workload (↓) |" in (out / "table1.md").read_text()
    with pytest.raises(SystemExit) as end:
        analysis_main([str(csv_path), "--out", str(study["tmp"] / "never"), "--protocol", "nowhere.toml"])
    assert end.value.code == 2 and not (study["tmp"] / "never").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "error: --protocol nowhere.toml: no such file; expected a study protocol TOML file"
