"""Export (design 3.6): psych-DS layout, a codebook covering every column, the tidy measures table."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from study.errors import UserError
from study.export import TABLES, export_study, table_file_name

PSYCHDS_NAME = re.compile(r"([a-z]+-[a-zA-Z0-9]+)(_[a-z]+-[a-zA-Z0-9]+)*_data\.csv")


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def filled(store):
    """P01 (person, demographics) with a failed then successful SAG attempt, a trajectory, answers and a
    preference; S01 simulated with one success; a practice attempt."""
    store.enroll("P01", {"age": 31, "gender": "man", "handedness": "right", "robot_experience": 2})
    store.enroll("S01", simulated=True)
    fail = store.begin_attempt("P01", "pick_and_place", "sag", started_at=10.0)
    store.finish_attempt(fail, "failure", "tipped", {"completion_time_s": 12.0, "input_magnitude": 40.0,
                                                     "input_integral_s": 4.0, "ended_at": 22.0})
    ok = store.begin_attempt("P01", "pick_and_place", "sag", started_at=30.0)
    with store.trajectory_writer(ok) as w:
        for i in range(5):
            w.append({"time": 0.1 * i, "ee_position": np.array([0.5, 0.2, 0.1]), "alpha": 0.5,
                      "confidences": [0.3, 0.7], "predicted_index": 1, "phase": "grasping",
                      "gripper_closed": i > 2, "mode": "z"})
    store.record_intents(ok, 0.0, [np.array([0.63, 0.31, 0.05])])
    store.record_intents(ok, 0.2, [])
    store.finish_attempt(ok, "success", "", {"completion_time_s": 41.5, "input_magnitude": 120.0,
                                             "input_integral_s": 12.0, "mode_switches": 4, "gripper_actions": 2})
    sim = store.begin_attempt("S01", "pick_and_place", "teleop")
    store.finish_attempt(sim, "success", "", {"completion_time_s": 60.0, "input_magnitude": 300.0,
                                              "input_integral_s": 30.0})
    practice = store.begin_attempt("P01", "teleop_grasp", "teleop", phase="practice")
    store.finish_attempt(practice, "success", "", {"completion_time_s": 30.0})
    store.save_answer("P01", "pick_and_place", "sag", "trust", 6)
    store.save_answer("P01", "pick_and_place", "sag", "frustration", 2)
    store.save_preference("P01", "pick_and_place", "II", 'liked "II", a lot')
    store.log_event("P01", "note", {"text": "all fine"})
    return store


def test_export_layout_is_psychds(filled, tmp_path):
    out = export_study(filled.path, tmp_path / "export")
    names = sorted(p.name for p in (out / "data").iterdir())
    assert names == sorted(table_file_name("vosapaper", t) for t in TABLES)
    assert all(PSYCHDS_NAME.fullmatch(n) for n in names)
    desc = json.loads((out / "dataset_description.json").read_text())
    assert desc["@context"] == "https://schema.org" and desc["@type"] == "Dataset"
    assert desc["name"] and desc["description"]
    measured = {v["name"] for v in desc["variableMeasured"]}
    headers = set()
    for path in (out / "data").iterdir():
        with open(path, newline="") as f:
            headers |= set(next(csv.reader(f)))
    assert headers == measured  # psych-DS: every column header of every data file, and nothing else
    assert (out / "materials" / "paper.toml").read_text() == filled.protocol.text
    assert (out / "materials" / "scenes" / "shelving.toml").is_file()


def test_codebook_covers_every_column_of_every_table(filled, tmp_path):
    out = export_study(filled.path, tmp_path / "export")
    book = _read(out / "codebook.csv")
    assert all(row["type"] in {"string", "integer", "number", "boolean", "datetime", "json"} for row in book)
    assert all(row["description"] for row in book)
    described = {(row["table"], row["column"]) for row in book}
    actual = set()
    for table in TABLES:
        with open(out / "data" / table_file_name("vosapaper", table), newline="") as f:
            actual |= {(table, c) for c in next(csv.reader(f))}
    assert described == actual


def test_measures_table_content(filled, tmp_path):
    out = export_study(filled.path, tmp_path / "export")
    rows = _read(out / "data" / table_file_name("vosapaper", "measures"))
    assert list(rows[0]) == ["participant", "task", "treatment", "measure", "value", "simulated", "attempt",
                             "outcome", "counted", "position"]
    got = [(r["participant"], r["treatment"], r["measure"], r["value"], r["attempt"], r["outcome"], r["counted"])
           for r in rows]
    assert got == [
        ("P01", "sag", "time_s", "12.0", "1", "failure", "false"),
        ("P01", "sag", "input_magnitude", "40.0", "1", "failure", "false"),
        ("P01", "sag", "input_integral_s", "4.0", "1", "failure", "false"),
        ("P01", "sag", "time_s", "41.5", "2", "success", "true"),
        ("P01", "sag", "input_magnitude", "120.0", "2", "success", "true"),
        ("P01", "sag", "input_integral_s", "12.0", "2", "success", "true"),
        ("P01", "sag", "trust", "6", "", "", "true"),
        ("P01", "sag", "frustration", "2", "", "", "true"),
        ("S01", "teleop", "time_s", "60.0", "1", "success", "true"),
        ("S01", "teleop", "input_magnitude", "300.0", "1", "success", "true"),
        ("S01", "teleop", "input_integral_s", "30.0", "1", "success", "true"),
    ]
    assert {r["simulated"] for r in rows if r["participant"] == "S01"} == {"true"}
    assert {r["task"] for r in rows} == {"pick_and_place"}  # practice stays out of the measures


def test_other_tables(filled, tmp_path):
    out = export_study(filled.path, tmp_path / "export")

    def table(name):
        return _read(out / "data" / table_file_name("vosapaper", name))

    attempts = table("attempts")
    assert [(a["block"], a["outcome"], a["counted"], a["label"]) for a in attempts] == [
        ("task", "failure", "false", "II"), ("task", "success", "true", "II"), ("practice", "success", "false", ""),
        ("task", "success", "true", "III"),
    ]
    assert attempts[1]["mode_switches"] == "4" and attempts[0]["reason"] == "tipped"
    traj = table("trajectories")
    assert len(traj) == 5 and traj[2]["time_s"] == "0.2" and traj[2]["confidences"] == "[0.3,0.7]"
    assert [t["gripper_closed"] for t in traj] == ["false"] * 3 + ["true"] * 2 and traj[0]["homing"] == ""
    assert traj[0]["mode"] == "z" and traj[0]["predicted_index"] == "1"
    intents = table("intents")
    assert [(r["set_seq"], r["intent_index"], r["x"]) for r in intents] == [("0", "0", "0.63"), ("1", "", "")]
    prefs = table("preferences")
    assert (prefs[0]["preference"], prefs[0]["label"], prefs[0]["comment"]) == ("sag", "II", 'liked "II", a lot')
    answers = table("answers")
    assert [(a["item"], a["higher_is_better"]) for a in answers] == [("trust", "true"), ("frustration", "false")]
    demo = table("demographics")
    assert demo == [{"participant": "P01", "age": "31", "gender": "man", "handedness": "right",
                     "robot_experience": "2", "game_experience": ""}]
    # Demographics are never joined into trial data.
    for name in ("attempts", "measures", "trajectories", "answers", "participants"):
        with open(out / "data" / table_file_name("vosapaper", name), newline="") as f:
            assert not {"age", "gender", "handedness"} & set(next(csv.reader(f)))
    assert len(table("allocations")) == 2 * 3 * 3


def test_re_export_replaces_and_foreign_folders_are_refused(filled, tmp_path):
    out = tmp_path / "export"
    export_study(filled.path, out)
    filled.save_answer("P01", "pick_and_place", "vosa", "trust", 7)
    export_study(filled.path, out)
    rows = _read(out / "data" / table_file_name("vosapaper", "answers"))
    assert len(rows) == 3
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temp folders left
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "chapter1.tex").write_text("keep me")
    with pytest.raises(UserError, match="not empty"):
        export_study(filled.path, foreign)
    assert [p.name for p in foreign.iterdir()] == ["chapter1.tex"]


def test_the_analysis_reads_the_export(store, tmp_path):
    """The contract with analysis/: its reader takes this export (and the database) as they are."""
    data_module = pytest.importorskip("analysis.data")
    p = store.protocol
    for i in range(6):
        participant = store.enroll(None)
        for task, order in participant.allocation.items():
            for k, treatment in enumerate(order):
                if k == 0:  # a failed first try, re-attempted (the paper's rule)
                    a = store.begin_attempt(participant.code, task, treatment)
                    store.finish_attempt(a, "failure", "tipped", {"completion_time_s": 5.0, "input_magnitude": 1.0})
                a = store.begin_attempt(participant.code, task, treatment)
                store.finish_attempt(a, "success", "", {"completion_time_s": 30.0 + i + k,
                                                        "input_magnitude": 100.0 + k, "input_integral_s": 10.0})
                for item in p.questionnaire.item_ids:
                    store.save_answer(participant.code, task, treatment, item, 1 + (i + k) % 7)
            store.save_preference(participant.code, task, ("I", "II", "III", "none")[i % 4])
    out = export_study(store.path, tmp_path / "export")
    data = data_module.load_source(out)
    m = data.measures
    # One value per participant x task x treatment x measure (time, input magnitude, input integral, 7 items):
    # the successful attempt.
    assert len(m) == 6 * 3 * 3 * (3 + 7)
    assert not m.duplicated(["participant", "task", "treatment", "measure"]).any()
    times = set(m.loc[m["measure"] == "time_s", "value"])
    assert 30.0 in times and 5.0 not in times  # the failed attempts' times are not the ones that count
    assert len(data.preferences) == 6 * 3
