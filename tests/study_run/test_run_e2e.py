"""End to end: the real ``vosa-study run`` through a pipe, the PyBullet world, the real policies and storage.

The test protocol (tests/study_run/data/run-short.toml) has one practice and one grasp task under Teleop, SAG
and VOSA; the scripts in data/scripts/ really complete it (the can at (0.55, 0.40), the sensing pose the
authors' reset pose, TCP at about (0.281, 0.397, 0.087), the gripper level). Every stored value is checked
against what was typed and played.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import time

import pytest

from study.storage import StudyStore
from tests.study_run.cli_driver import Cli
from tests.study_run.helpers import DATA, make_store

SCRIPTS = DATA / "scripts"
ANSWERS = {0: ("6", "2"), 1: ("3", "5"), 2: ("7", "1")}
ITEMS = ("helpfulness", "frustration")

pytestmark = pytest.mark.slow


def run_args(db, code="P01", scripts=SCRIPTS):
    return ("run", code, "--world", "sim", "--input", "scripted", "--script", str(scripts), "--db", str(db))


def test_whole_participant_through_the_real_command_and_the_lock(tmp_path):
    db = make_store(tmp_path)
    cli = Cli(*run_args(db))
    cli.wait_for("Practice 1 of 1, attempt 1")
    # While this process holds P01, a second run of P01 is refused with one line.
    second = Cli(*run_args(db))
    assert second.finish(60) == 2
    lines = [line for line in second.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "P01 is being run by another process" in lines[0], second.output
    cli.send("what", "n", "chair moved closer", "")  # junk is re-asked, the note is stored
    for position in range(3):
        cli.wait_for("attempt 1 of 2: Enter/s", count=position + 2)
        cli.send("s")
        cli.wait_for("question 1 of 2", count=position + 1)
        cli.send("8", ANSWERS[position][0], ANSWERS[position][1], "y")
        cli.wait_for("your answers are saved", count=position + 1)
    cli.wait_for("your choice:")
    cli.send("4", "II", "the second felt fastest", "y")
    assert cli.finish() == 0, cli.output
    text = cli.output
    assert "Session P01 is complete" in text and "please type one whole number from 1 to 7" in text
    assert "please type Enter (or s), n, q or a" in text
    for name in ("teleop", "sag", "vosa"):
        assert f"{name} " not in text.lower() and f"{name}\n" not in text.lower()

    with StudyStore.open(db) as store:
        order = store.allocation("P01")["grasp"]
        assert store.completed_steps("P01") == set(store.protocol.step_keys(store.allocation("P01")))
        answers = {(a.treatment, a.item): a.value for a in store.answers("P01")}
        assert answers == {
            (order[p], item): int(ANSWERS[p][k]) for p in range(3) for k, item in enumerate(ITEMS)
        }
        (pref,) = store.preferences("P01")
        assert (pref.task, pref.preference, pref.treatment, pref.comment) == (
            "grasp", "II", order[1], "the second felt fastest",
        )  # fmt: skip
        attempts = store.attempts("P01")
        assert [(a.phase, a.task, a.outcome) for a in attempts] == [("practice", "warmup", "success")] + [
            ("task", "grasp", "success")
        ] * 3
        assert [a.treatment for a in attempts[1:]] == list(order)
        for a in attempts:
            assert a.completion_time_s > 5 and a.input_magnitude > 0 and a.input_integral_s > 0
            assert a.input_magnitude == pytest.approx(10 * a.input_integral_s)
            assert a.gripper_actions == 1 and a.mode_switches >= 1 and a.ended_at >= a.started_at
            rows = store.trajectory(a.id)
            assert len(rows) == pytest.approx(a.completion_time_s * 10, abs=1.5)
            first, last = rows[0], rows[-1]
            assert first["t"] == 0.0 and [first["ee_x"], first["ee_y"], first["ee_z"]] == pytest.approx(
                [0.281, 0.397, 0.087], abs=0.01
            )  # the sensing pose
            assert last["ee_z"] > 0.05 and last["gripper_closed"] == 1 and {r["mode"] for r in rows} == {"xy", "z"}
            assert all(r["phase"] for r in rows) and all(r["alpha"] is not None for r in rows)
        by_treatment = {a.treatment: a for a in attempts[1:]}
        sag_rows = store.trajectory(by_treatment["sag"].id)
        # SAG knows the can from the oracle: one goal, predicted, with the robot taking over (alpha 1)
        assert json.loads(sag_rows[20]["confidences"])[0] > 0.4 and sag_rows[20]["alpha"] == pytest.approx(1.0)
        assert [sag_rows[20]["pred_x"], sag_rows[20]["pred_y"]] == pytest.approx([0.55, 0.40])
        # the scripts' stick time: teleop 5.2 + lift; sag 0.4 + lift; input magnitude in 0.1 s units
        assert by_treatment["sag"].input_magnitude < by_treatment["teleop"].input_magnitude
        notes = [e.payload["text"] for e in store.events("P01") if e.kind == "note"]
        assert notes == ["chair moved closer"]
    with sqlite3.connect(db) as conn:
        vosa_id = by_treatment["vosa"].id
        assert conn.execute("SELECT count(*) FROM intents WHERE attempt_id = ?", (vosa_id,)).fetchone()[0] >= 1
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def db_rows(db, sql, *params):
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    try:
        return conn.execute(sql, params).fetchall()
    finally:
        conn.close()


def wait_until(predicate, cli, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out; the output so far:\n{cli.output}"
        time.sleep(0.03)


def test_sigkill_and_ctrl_c_mid_attempt_mid_questionnaire_and_between_steps_then_resume(tmp_path):
    db = make_store(tmp_path)
    # 1. killed in the middle of the practice attempt (its trajectory is being written); paced to the wall
    # clock, as for a person at the joystick, so that the attempt is surely still running at the kill
    cli = Cli(*run_args(db), "--pace", "realtime")
    cli.wait_for("Practice 1 of 1, attempt 1")
    cli.send("")
    begun = "SELECT count(*) FROM attempts WHERE outcome IS NULL"
    in_flight = "SELECT count(*) FROM attempts a JOIN trajectory t ON t.attempt_id = a.id WHERE a.outcome IS NULL"
    wait_until(lambda: db_rows(db, begun)[0][0] > 0, cli)
    # Wait for a trajectory batch (flushed every 0.5 s) while the attempt lasts, so the kill proves that
    # committed samples survive.
    wait_until(lambda: db_rows(db, in_flight)[0][0] > 0, cli)
    logged = db_rows(db, in_flight)[0][0]
    assert db_rows(db, begun)[0][0] == 1
    cli.kill()
    # 2. resumed: the cut-off attempt is kept as interrupted and repeated; Ctrl-C in the repeat (paced, so
    # that the signal surely lands while the attempt runs)
    cli = Cli(*run_args(db), "--pace", "realtime")
    cli.wait_for("Practice 1 of 1, attempt 1 of 2, 1 interrupted")
    assert "1 attempt(s) cut off last time are kept as interrupted" in cli.output
    cli.send("")
    wait_until(lambda: db_rows(db, begun)[0][0] > 0, cli)
    # Into the control loop: a trajectory batch of the repeat is written (a fixed sleep after the attempt's row
    # could land the signal while a loaded machine still builds the world).
    wait_until(lambda: db_rows(db, in_flight)[0][0] > 0, cli)
    cli.proc.send_signal(signal.SIGINT)
    assert cli.finish() == 130, cli.output
    assert "The arm is stopped. The attempt is kept as interrupted" in cli.output
    assert "Traceback" not in cli.output
    # 3. resumed again; killed after one answer
    cli = Cli(*run_args(db))
    cli.wait_for("Practice 1 of 1, attempt 1 of 2, 2 interrupted")
    assert "cut off last time" not in cli.output  # Ctrl-C finished its attempt as interrupted itself
    cli.send("")
    cli.wait_for("attempt 1 of 2: Enter/s")
    cli.send("s")
    cli.wait_for("question 1 of 2")
    cli.send(ANSWERS[0][0])
    cli.wait_for("question 2 of 2")
    cli.kill()
    assert db_rows(db, "SELECT count(*) FROM answers") == [(0,)]
    # 4. resumed at that questionnaire; killed right after it was confirmed, between two steps
    cli = Cli(*run_args(db))
    cli.wait_for("question 1 of 2")
    assert "Resuming session P01: 2 of 8 steps done" in cli.output
    cli.send(ANSWERS[0][0], ANSWERS[0][1], "y")
    cli.wait_for("your answers are saved")
    cli.kill()
    # 5. resumed at the next treatment's attempt: finish the session
    cli = Cli(*run_args(db))
    for position in (1, 2):
        cli.wait_for("attempt 1 of 2: Enter/s", count=position)
        cli.send("s")
        cli.wait_for("question 1 of 2", count=position)
        cli.send(*ANSWERS[position], "y")
    cli.wait_for("your choice:")
    cli.send("I", "", "y")
    assert cli.finish() == 0, cli.output
    assert "Resuming session P01: 3 of 8 steps done" in cli.output

    assert db_rows(db, "PRAGMA integrity_check") == [("ok",)]
    with StudyStore.open(db) as store:
        order = store.allocation("P01")["grasp"]
        assert store.completed_steps("P01") == set(store.protocol.step_keys(store.allocation("P01")))
        answers = sorted((a.treatment, a.item, a.value) for a in store.answers("P01"))
        assert answers == sorted(
            (order[p], item, int(ANSWERS[p][k])) for p in range(3) for k, item in enumerate(ITEMS)
        )
        attempts = store.attempts("P01")
        assert [(a.phase, a.attempt, a.outcome) for a in attempts] == [
            ("practice", 1, "interrupted"), ("practice", 2, "interrupted"), ("practice", 3, "success"),
            ("task", 1, "success"), ("task", 1, "success"), ("task", 1, "success"),
        ]  # fmt: skip
        assert len(store.trajectory(attempts[0].id)) >= logged  # what the killed attempt committed is kept
        assert attempts[1].reason == "interrupted (Ctrl-C)" and attempts[1].completion_time_s >= 0
        (pref,) = store.preferences("P01")
        assert (pref.preference, pref.treatment, pref.comment) == ("I", order[0], "")


