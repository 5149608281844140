"""A study database read through the real ``study.export.export_study`` (the analysis never reads the schema):
the contract between the study's export and the analysis, end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.data import load_source
from analysis.options import AnalysisOptions
from analysis.results import analyze

REPO = Path(__file__).resolve().parents[2]
ITEMS = ("recognition", "control", "speed", "helpfulness", "trust", "frustration", "collaboration")
pytestmark = pytest.mark.slow  # a real study database, exported and analysed: about 5 s


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from study.protocol import load_protocol
    from study.storage import StudyStore

    path = tmp_path_factory.mktemp("db") / "vosapaper.db"
    store = StudyStore.create(path, load_protocol(REPO / "protocols" / "paper.toml"))
    rng = np.random.default_rng(0)
    try:
        for i in range(4):
            code = f"P{i + 1:02d}"
            store.enroll(code, simulated=True)
            for task in ("pick_and_place", "deceptive_grasping", "shelving"):
                for treatment, mean in (("teleop", 90.0), ("sag", 70.0), ("vosa", 60.0)):
                    if i == 0 and treatment == "sag":
                        failed = store.begin_attempt(code, task, treatment, started_at=1.0)
                        store.finish_attempt(failed, "failure", "tipped", {
                            "completion_time_s": 10.0, "input_magnitude": 5.0, "input_integral_s": 0.5})
                    ok = store.begin_attempt(code, task, treatment, started_at=2.0)
                    store.finish_attempt(ok, "success", "", {
                        "completion_time_s": mean + float(rng.normal(0, 5)),
                        "input_magnitude": 3 * mean + float(rng.normal(0, 9)), "input_integral_s": mean / 3})
                    for item in ITEMS:
                        store.save_answer(code, task, treatment, item, int(rng.integers(1, 8)))
                store.save_preference(code, task, "II", "")
    finally:
        store.close()
    return path


def test_a_database_is_analysed_through_its_export(database: Path) -> None:
    data = load_source(database)
    assert data.source == str(database) and data.participants == ["P01", "P02", "P03", "P04"]
    assert data.simulated == "all"
    # The items come from the protocol the database stores.
    assert data.vocabulary.likert_keys == ITEMS and str(database) in data.vocabulary.source
    assert data.preferences is not None and len(data.preferences) == 4 * 3
    assert set(data.preferences["preference_key"]) <= {"teleop", "sag", "vosa"}
    assert "several attempts" in data.attempt_summary
    results = analyze(data, AnalysisOptions())
    entry = results.entry("pick_and_place", "time_s")
    assert entry is not None and entry.record["n"] == 4 and entry.record["rm_anova"]["df2"] == 6
    assert {e.measure_key for e in results.entries} == {"time_s", "input_magnitude", "input_integral_s",
                                                        *ITEMS}


def test_the_attempt_rule_reaches_the_database_rows(database: Path) -> None:
    def p01_sag_time(attempt: str) -> float:
        m = load_source(database, attempt=attempt).measures
        sel = m[(m["participant"] == "P01") & (m["treatment_key"] == "sag") & (m["measure_key"] == "time_s")
                & (m["task_key"] == "shelving")]
        return float(sel["value"].iloc[0])

    assert p01_sag_time("first") == 10.0  # the failed first attempt
    assert p01_sag_time("successful") != 10.0
    assert p01_sag_time("last") == p01_sag_time("successful")
