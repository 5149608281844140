"""Edge cases a new user hit: the real arm without an address, odd Likert values, an unknown --treatment, a
5 MB task name in the figures."""

from __future__ import annotations

import dataclasses

import pandas as pd
import pytest

from tests.study_run.helpers import DATA, make_store
from tests.study_run.test_run_e2e import db_rows


def test_run_on_the_arm_without_an_address_fails_before_the_session_starts(run_cli, tmp_path, monkeypatch):
    for var in ("VOSA_KINOVA_IP", "VOSA_KINOVA_USERNAME", "VOSA_KINOVA_PASSWORD"):
        monkeypatch.delenv(var, raising=False)
    db = make_store(tmp_path)
    code, _, err = run_cli("run", "P01", "--world", "kinova", "--input", "scripted", "--script",
                             str(DATA / "scripts"), "--db", str(db), stdin="")
    assert code == 2 and err.count("\n") == 1 and "--kinova-ip" in err, err
    assert db_rows(db, "SELECT kind FROM events WHERE code = 'P01'") == [("enrolled",)]  # no session_start


def _tidy(tmp_path, value: str):
    from analysis.synthetic import generate_study

    measures, _ = generate_study(4, 0)
    row = measures.index[measures["measure"] == "trust"][0]
    measures.loc[row, "value"] = value
    path = tmp_path / "tidy.csv"
    path.write_text(measures.to_csv(index=False, lineterminator="\n"))
    return path, row + 2


@pytest.mark.parametrize(("value", "expected"), [("3.5", "whole-number Likert"), ("8", "Likert answer from 1 to 7"),
                                                ("0", "Likert answer from 1 to 7")])
def test_the_analysis_refuses_a_likert_value_off_the_scale(run_cli, tmp_path, value, expected):
    path, line = _tidy(tmp_path, value)
    code, _, err = run_cli("analyze", str(path), "--out", "res")
    assert code == 2 and err.count("\n") == 1, err
    assert "tidy.csv" in err and f"line {line}" in err and expected in err
    assert not (tmp_path / "res").exists()


def test_the_analysis_refuses_an_unknown_treatment_option(run_cli, tidy_csv, tmp_path):
    code, _, err = run_cli("analyze", str(tidy_csv), "--out", "res", "--treatment", "vosaa")
    assert code == 2 and "--treatment vosaa: no such treatment" in err and "vosa" in err
    code, _, err = run_cli("analyze", str(tidy_csv), "--out", "res", "--reference", "nobody")
    assert code == 2 and "--reference nobody" in err
    assert not (tmp_path / "res").exists()


def test_a_5_mb_task_name_is_shortened_in_the_figures(tidy_csv):
    from analysis.data import load_source
    from analysis.figures import LABEL_MAX_CHARS, figure_measures, figure_preferences, render
    from analysis.options import AnalysisOptions
    from analysis.results import analyze

    data = load_source(tidy_csv)
    task = data.tasks[0]
    long_name = "grasp the " + "very " * 1_000_000 + "long thing"  # 5 MB
    data = dataclasses.replace(data, names={**data.names, task: long_name},
                               preferences=pd.DataFrame({"participant": data.participants[:2], "task": [task] * 2,
                                                         "preference": ["vosa"] * 2, "task_key": [task] * 2,
                                                         "preference_key": ["vosa"] * 2}))
    results = analyze(data, AnalysisOptions())
    for fig in (figure_measures(results), figure_preferences(data)):
        labels = [t.get_text() for ax in fig.axes for t in ax.get_xticklabels()]
        assert labels and max(len(s) for s in labels) <= LABEL_MAX_CHARS
        assert render(fig)["png"][:4] == b"\x89PNG"
