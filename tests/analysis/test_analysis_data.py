"""Reading sources: name matching, refusals with one clear line, missing cells, attempts, preferences,
export directories and databases."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import pandas as pd
import pytest

from analysis.data import load_source
from analysis.options import AnalysisOptions
from analysis.results import analyze
from study.errors import UserError

HEADER = "participant,task,treatment,measure,value"


def write(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def grid(participants: int = 4, treatments: tuple[str, ...] = ("teleop", "sag", "vosa"),
         measure: str = "time_s", task: str = "shelving") -> list[str]:
    rows = [HEADER]
    for i in range(participants):
        for j, t in enumerate(treatments):
            v = 50 + 10 * j + i * (j + 1) % 3 if measure == "time_s" else 1 + (i + 2 * j) % 7
            rows.append(f"P{i:02d},{task},{t},{measure},{v}")
    return rows


def test_names_match_without_case_and_keep_the_datas_spelling(tmp_path: Path) -> None:
    rows = [HEADER]
    spellings = ["SAG", "sag", "Sag", "SAG"]
    for i, sag in enumerate(spellings):
        rows += [f"P{i},Shelving,Teleop,Time_S,{60 + i}", f"P{i},Shelving,{sag},Time_S,{50 + i * 2}",
                 f"P{i},Shelving,VOSA,Time_S,{45 + i}"]
    data = load_source(write(tmp_path / "m.csv", rows))
    assert data.treatments == ["teleop", "sag", "vosa"]
    assert data.spell("sag") == "SAG"  # the most frequent spelling
    assert data.spell("shelving") == "Shelving" and data.spell("time_s") == "Time_S"
    result = analyze(data, AnalysisOptions()).entries[0].record
    assert result["task"] == "Shelving" and [t["treatment"] for t in result["treatments"]] == ["Teleop", "SAG", "VOSA"]
    assert result["n"] == 4


def test_the_papers_table_labels_are_accepted_as_item_names(tmp_path: Path) -> None:
    rows = [HEADER] + [f"P{i},shelving,{t},{item},{3 + (i + j) % 3}" for i in range(3)
                       for j, t in enumerate(("teleop", "sag", "vosa")) for item in ("Help", "Future Collab.")]
    data = load_source(write(tmp_path / "m.csv", rows))
    assert data.measure_keys == ["helpfulness", "collaboration"]
    assert data.spell("collaboration") == "Future Collab."


def test_duplicates_are_refused_naming_the_cell_and_lines(tmp_path: Path) -> None:
    rows = [*grid(), "P01,shelving,SAG,time_s,99"]
    with pytest.raises(UserError, match=r"duplicate rows for participant P01, task shelving, treatment sag.*lines"):
        load_source(write(tmp_path / "m.csv", rows))


@pytest.mark.parametrize(
    ("bad_row", "message"),
    [
        ("P09,shelving,sag,time_s,fast", r"line 14: column 'value': expected a finite number, got 'fast'"),
        ("P09,shelving,sag,trust,9", r"line 14: measure 'trust': expected a Likert answer from 1 to 7"),
        ("P09,shelving,sag,time_s,-3", r"line 14: measure 'time_s': expected a positive time"),
        (",shelving,sag,time_s,3", r"line 14: column 'participant' is empty"),
    ],
)
def test_bad_values_are_refused_with_their_line(tmp_path: Path, bad_row: str, message: str) -> None:
    with pytest.raises(UserError, match=message):
        load_source(write(tmp_path / "m.csv", [*grid(), bad_row]))


def test_missing_columns_and_unknown_sources_are_refused(tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"missing column.*value"):
        load_source(write(tmp_path / "m.csv", ["participant,task,treatment,measure", "P1,shelving,sag,time_s"]))
    with pytest.raises(UserError, match="no such file"):
        load_source(tmp_path / "absent.csv")
    with pytest.raises(UserError, match="unknown kind of source"):
        load_source(write(tmp_path / "m.xlsx", ["x"]))
    with pytest.raises(UserError, match="empty"):
        load_source(write(tmp_path / "e.csv", []))
    with pytest.raises(UserError, match="--attempt"):
        load_source(write(tmp_path / "ok.csv", grid()), attempt="best")


def test_a_missing_cell_drops_that_participant_from_that_test_only(tmp_path: Path) -> None:
    rows = grid(5) + grid(5, measure="trust")[1:]
    rows = [r for r in rows if not r.startswith("P02,shelving,vosa,time_s")]
    # P03's SAG time: written as NA (a missing cell, not a bad value).
    rows = ["P03,shelving,sag,time_s,NA" if r.startswith("P03,shelving,sag,time_s,") else r for r in rows]
    results = analyze(load_source(write(tmp_path / "m.csv", rows)), AnalysisOptions())
    time = results.entry("shelving", "time_s")
    trust = results.entry("shelving", "trust")
    assert time is not None and trust is not None
    assert time.record["dropped"] == [{"participant": "P02", "reason": "no value for vosa"},
                                      {"participant": "P03", "reason": "no value for sag"}]
    assert time.record["n"] == 3 and time.record["rm_anova"]["df2"] == 4
    assert trust.record["dropped"] == [] and trust.record["n"] == 5


def attempts_csv(tmp_path: Path) -> Path:
    rows = [HEADER + ",attempt,outcome"]
    for i in range(3):
        for t in ("teleop", "sag", "vosa"):
            rows.append(f"P{i},shelving,{t},time_s,{100 + i * 7 + len(t)},1,success")
            rows.append(f"P{i},shelving,{t},trust,{4 + i % 2},,")
    rows = [r for r in rows if not r.startswith("P1,shelving,sag,time_s")]
    rows += ["P1,shelving,sag,time_s,40,1,failure: object tipped over", "P1,shelving,sag,time_s,120,2,success",
             "P1,shelving,sag,time_s,5,3,interrupted"]
    # P2's VOSA: no successful attempt at all.
    rows = [r for r in rows if not r.startswith("P2,shelving,vosa,time_s")]
    rows += ["P2,shelving,vosa,time_s,30,1,failure: object left the workspace"]
    return write(tmp_path / "attempts.csv", rows)


def value(data, participant: str, treatment: str, measure: str = "time_s") -> float:
    m = data.measures
    sel = m[(m["participant"] == participant) & (m["treatment_key"] == treatment) & (m["measure_key"] == measure)]
    assert len(sel) == 1
    return float(sel["value"].iloc[0])


def test_which_attempt_counts(tmp_path: Path) -> None:
    path = attempts_csv(tmp_path)
    successful = load_source(path)
    assert value(successful, "P1", "sag") == 120  # the successful one; the interrupted one never counts
    assert "P2, shelving, vosa: no successful attempt" in successful.attempt_notes[0]
    assert successful.unsuccessful == (("P2", "shelving", "vosa"),)
    assert successful.measures.query("participant == 'P2' and treatment_key == 'vosa' and measure_key == 'time_s'"
                                     ).empty
    assert "1 of 9" in successful.attempt_summary
    assert value(load_source(path, attempt="first"), "P1", "sag") == 40
    assert value(load_source(path, attempt="last"), "P1", "sag") == 120
    assert value(load_source(path, attempt="last"), "P2", "vosa") == 30
    assert value(successful, "P1", "sag", "trust") == 5  # questionnaire rows are attempt-independent
    entry = analyze(successful, AnalysisOptions()).entry("shelving", "time_s")
    assert entry is not None and entry.record["dropped"] == [{"participant": "P2", "reason": "no value for vosa"}]


def test_several_attempts_without_an_outcome_need_first_or_last(tmp_path: Path) -> None:
    rows = [HEADER + ",attempt"] + [f"P{i},shelving,{t},time_s,{50 + i},1" for i in range(3) for t in ("sag", "vosa")]
    rows.append("P0,shelving,sag,time_s,70,2")
    with pytest.raises(UserError, match="no 'outcome' column"):
        load_source(write(tmp_path / "m.csv", rows))
    assert value(load_source(tmp_path / "m.csv", attempt="last"), "P0", "sag") == 70


def test_preferences_are_matched_and_checked(tmp_path: Path) -> None:
    measures = write(tmp_path / "m.csv", grid(3))
    prefs = write(tmp_path / "p.csv", ["participant,task,preference", "P00,Shelving,VOSA", "P01,shelving,none",
                                       "P02,shelving,Sag"])
    data = load_source(measures, preferences=prefs)
    assert data.preferences is not None
    assert list(data.preferences["preference_key"]) == ["vosa", "no preference", "sag"]
    assert list(data.preferences["preference"]) == ["vosa", "no preference", "sag"]  # the measures' spelling
    write(prefs, ["participant,task,preference", "P00,shelving,Treatment II"])
    with pytest.raises(UserError, match=r"line 2: preference 'Treatment II' is not a treatment"):
        load_source(measures, preferences=prefs)
    write(prefs, ["participant,task,preference", "P00,shelving,vosa", "P00,SHELVING,sag"])
    with pytest.raises(UserError, match="duplicate rows for participant P00, task"):
        load_source(measures, preferences=prefs)


def export_dir(root: Path, simulated: str = "true", attempts: bool = False) -> Path:
    data = root / "data"
    data.mkdir(parents=True)
    (root / "dataset_description.json").write_text('{"name": "test"}\n')
    rows = [r + f",{simulated}" for r in grid(4)]
    rows[0] = HEADER + ",simulated"
    write(data / "study-x_table-measures_data.csv", rows)
    write(data / "study-x_table-preferences_data.csv",
          ["participant,task,preference,comment", "P00,shelving,vosa,", "P01,shelving,sag,nice"])
    if attempts:
        write(data / "study-x_table-attempts_data.csv",
              ["participant,task,treatment,attempt,outcome,time_s,input_magnitude"]
              + [f"P{i:02d},shelving,{t},1,success,{50 + i},{200 + i}" for i in range(4) for t in ("teleop", "sag")]
              + [f"P{i:02d},shelving,vosa,1,failure: tipped,{20 + i},{90}" for i in range(4)]
              + [f"P{i:02d},shelving,vosa,2,success,{45 + i},{180}" for i in range(4)])
    return root


def test_export_directory_with_simulated_flag_and_preferences(tmp_path: Path) -> None:
    data = load_source(export_dir(tmp_path / "export"))
    assert data.simulated == "all" and data.preferences is not None and len(data.preferences) == 2
    assert load_source(export_dir(tmp_path / "real", simulated="false")).simulated == "none"
    with pytest.raises(UserError, match="needs the attempts table"):
        load_source(tmp_path / "export", attempt="first")


def test_export_attempts_table_serves_the_first_attempt_rule(tmp_path: Path) -> None:
    root = export_dir(tmp_path / "export", attempts=True)
    first = load_source(root, attempt="first")
    assert value(first, "P01", "vosa") == 21 and value(first, "P01", "vosa", "input_magnitude") == 90
    assert first.simulated == "all"


def test_a_directory_without_an_export_is_refused(tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"no \*_table-measures_data.csv"):
        load_source(tmp_path)


def test_a_database_is_read_through_study_export(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    def export_study(db_path: Path, out_dir: Path) -> None:
        calls.append(db_path)
        export_dir(out_dir / "inner")
        for f in (out_dir / "inner").rglob("*"):
            target = out_dir / f.relative_to(out_dir / "inner")
            target.parent.mkdir(parents=True, exist_ok=True)
            if f.is_file():
                target.write_bytes(f.read_bytes())

    monkeypatch.setitem(sys.modules, "study.export", types.SimpleNamespace(export_study=export_study))
    db = tmp_path / "study.db"
    db.write_bytes(b"")
    data = load_source(db)
    assert calls == [db] and data.source == str(db) and len(data.participants) == 4


def test_a_database_without_study_export_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "study.export", types.ModuleType("study.export"))
    db = tmp_path / "study.db"
    db.write_bytes(b"")
    with pytest.raises(UserError, match="export_study"):
        load_source(db)


def test_unknown_measures_are_ignored_and_listed(tmp_path: Path) -> None:
    rows = grid(3) + [f"P{i:02d},shelving,sag,mode_switches,4" for i in range(3)]
    data = load_source(write(tmp_path / "m.csv", rows))
    assert data.ignored_measures == ("mode_switches",) and data.measure_keys == ["time_s"]
    assert isinstance(data.measures, pd.DataFrame)
