"""The pilot end to end: simulated participants through the real session runner, two worker processes, the
database's integrity, the analysis report, and a kill -9 followed by a restart that finishes without duplicates."""

from __future__ import annotations

import csv
import shutil
import sqlite3
import sys
from pathlib import Path

import pytest

from study.errors import UserError
from study.pilot import EXPERIENCE_EVENT, check_pilot_database, prepare_pilot, run_pilot
from study.storage import StudyStore
from tests.support.kill import sigkill_group_when

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "protocols" / "scenes"

PROTOCOL = """
study_id = "pilottest"
title = "Pilot test: one grasp task, one practice"
planned_n = 2
control_rate_hz = 10
speed_m_s = 0.05
perception_rate_hz = 2

[camera]
width = 160
height = 120

[assistance]
w1 = 0.3
w2 = 0.7
alpha_function = "piecewise"
alpha_low = 0.4
alpha_high = 0.7
alpha_max = 0.8
idle_takeover = true
normalise_input = true

[counter]
kind = "geometric"

[treatments.teleop]
kind = "teleop"
auto_return = false

[treatments.sag]
kind = "sag"

[treatments.vosa]
kind = "vosa"

[tasks.grasp]
scene = "scenes/practice_sag_grasp.toml"
time_limit_s = 60
max_attempts = 2

[practice.teleop_grasp]
scene = "scenes/practice_teleop_grasp.toml"
treatment = "teleop"
time_limit_s = 60
max_attempts = 1

[design]
kind = "williams"

[questionnaire]
scale_min = 1
scale_max = 7

[questionnaire.items.helpfulness]
text = "How helpful was the robot's behavior?"
anchors = ["Not at all helpful", "Very helpful"]
better = "higher"

[questionnaire.items.frustration]
text = "How frustrating was this task for you?"
anchors = ["Not at all frustrating", "Extremely frustrating"]
better = "lower"

[preference]
text = "Which treatment did you prefer for this task?"
comment = true
"""


@pytest.fixture
def protocol(tmp_path: Path) -> Path:
    (tmp_path / "scenes").mkdir()
    for name in ("practice_sag_grasp.toml", "practice_teleop_grasp.toml"):
        shutil.copy(SCENES / name, tmp_path / "scenes" / name)
    path = tmp_path / "pilot.toml"
    path.write_text(PROTOCOL, encoding="utf-8")
    return path


def _duplicates(db: Path) -> list[tuple]:
    conn = sqlite3.connect(db)
    try:
        # One successful attempt at most per step, one recorded step per key, one answer per item.
        return conn.execute(
            "SELECT code, block, task, treatment, count(*) FROM attempts WHERE outcome = 'success' "
            "GROUP BY 1, 2, 3, 4 HAVING count(*) > 1"
        ).fetchall() + conn.execute(
            "SELECT code, step_key, count(*) FROM steps GROUP BY 1, 2 HAVING count(*) > 1"
        ).fetchall()
    finally:
        conn.close()


@pytest.mark.slow
def test_pilot_with_two_jobs_gives_a_sound_database_and_a_report(protocol: Path, tmp_path: Path) -> None:
    db, out = tmp_path / "pilot.db", tmp_path / "out"
    seen: list[tuple[int, int]] = []
    summary = run_pilot(2, protocol, db, out, seed=5, jobs=2, progress=lambda d, t: seen.append((d, t)))
    assert summary.completed == summary.participants == ("P01", "P02")
    assert check_pilot_database(db) == []
    assert _duplicates(db) == []
    assert seen and seen[-1][0] == seen[-1][1] == 2 * 8  # practice + 3 x (attempt, questionnaire) + preference
    with StudyStore.open(db, verify=False) as store:
        assert all(p.simulated for p in store.participants())
        attempts = store.attempts()
        assert {a.phase for a in attempts} == {"practice", "task"}
        experiences = [e for e in store.events() if e.kind == EXPERIENCE_EVENT]
        assert len(experiences) == len(attempts)  # every attempt's experience is on record
        assert len(store.answers()) == 2 * 3 * 2 and len(store.preferences()) == 2
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "simulated" in report.lower()
    # The headline the command prints is the report's: one verdict per hypothesis, in order.
    assert [line.split(":")[0] for line in summary.headline] == ["H1", "H2", "H3", "H4", "H5"]
    for line in summary.headline:
        code, verdict = line.split(": ", 1)
        assert f"### {code}: {verdict}" in report
    measures = next((out / "export" / "data").glob("*table-measures_data.csv"))
    with measures.open(newline="", encoding="utf-8") as f:
        flags = {row["simulated"] for row in csv.DictReader(f)}
    assert flags == {"true"}


def _steps(db: Path) -> int:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0)
        try:
            return conn.execute("SELECT count(*) FROM steps").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


@pytest.mark.slow
def test_killed_pilot_restarts_and_finishes_without_duplicates(protocol: Path, tmp_path: Path) -> None:
    db, out = tmp_path / "pilot.db", tmp_path / "out"
    cmd = [sys.executable, "-m", "study", "pilot", "--participants", "2", "--protocol", str(protocol),
           "--seed", "3", "--jobs", "2", "--db", str(db), "--out", str(out)]
    sigkill_group_when(cmd, REPO, lambda: _steps(db) >= 3, 120, "the pilot")  # the pilot and its workers, mid-session
    done_before = _steps(db)
    assert 3 <= done_before < 16
    with pytest.raises(UserError, match="--seed 3"):
        prepare_pilot(db, protocol, 2, seed=4)  # another seed would make other people: refused
    summary = run_pilot(2, protocol, db, out, seed=3, jobs=2, analyze=False)
    assert summary.completed == ("P01", "P02")
    assert check_pilot_database(db) == []
    assert _duplicates(db) == []
    assert _steps(db) == 16


def test_pilot_refuses_a_database_with_real_participants(protocol: Path, tmp_path: Path) -> None:
    from study.protocol import load_protocol

    db = tmp_path / "study.db"
    with StudyStore.create(db, load_protocol(protocol)) as store:
        store.enroll("P01", simulated=False)
    with pytest.raises(UserError, match="holds real participants"):
        prepare_pilot(db, protocol, 2, seed=0)
    with StudyStore.open(db, verify=False) as store:
        assert [p.code for p in store.participants()] == ["P01"]  # nothing enrolled by the refused pilot


def test_prepare_pilot_enrolls_simulated_participants_up_to_n(protocol: Path, tmp_path: Path) -> None:
    db = tmp_path / "pilot.db"
    assert prepare_pilot(db, protocol, 2, seed=1) == ["P01", "P02"]
    assert prepare_pilot(db, protocol, 3, seed=1) == ["P01", "P02", "P03"]  # a larger N adds participants
    with StudyStore.open(db, verify=False) as store:
        assert all(p.simulated for p in store.participants())


# Run in a fresh interpreter: the participant's session until its first successful attempt is stored, then the
# process dies (os._exit, as SIGKILL would end it) before that attempt's step is recorded done.
_DIES_BETWEEN_ATTEMPT_AND_STEP = """
import os, sys
from study.pilot import run_participant
from study.storage import StudyStore

real = StudyStore.record_step_done
def record_step_done(self, code, step_key, payload=None):
    if payload and payload.get("outcome") == "success":
        os._exit(137)
    return real(self, code, step_key, payload)
StudyStore.record_step_done = record_step_done
run_participant(sys.argv[1], "P01", 0)
"""


@pytest.mark.slow
def test_a_run_killed_between_a_successful_attempt_and_its_step_does_not_attempt_it_again(
        protocol: Path, tmp_path: Path) -> None:
    import subprocess

    from study.pilot import run_participant

    db = tmp_path / "pilot.db"
    prepare_pilot(db, protocol, 1, seed=0)
    died = subprocess.run([sys.executable, "-c", _DIES_BETWEEN_ATTEMPT_AND_STEP, str(db)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert died.returncode == 137, died.stderr
    with StudyStore.open(db, verify=False) as store:
        (won,) = [a for a in store.attempts("P01") if a.outcome == "success"]
        assert not store.completed_steps("P01")  # the attempt is stored, its step is not
    _, end, done, total = run_participant(str(db), "P01", 0)
    assert (end, done) == ("completed", total)
    assert _duplicates(db) == []  # the resumed run took the stored success; it did not attempt the step again
    with StudyStore.open(db, verify=False) as store:
        again = [a for a in store.attempts("P01") if (a.task, a.treatment, a.phase) == (won.task, won.treatment,
                                                                                          won.phase)]
        assert [a.id for a in again] == [won.id]
