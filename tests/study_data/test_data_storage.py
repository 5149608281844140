"""The study database (design 3.6): schema checks, protocol freeze, enrollment, attempts, answers, trajectories."""

from __future__ import annotations

import sqlite3
import time

import numpy as np
import pytest

from study.errors import UserError
from study.protocol import load_protocol
from study.storage import SCHEMA_VERSION, StudyStore, resolve_db_path, validate_code


def test_create_sets_pragmas_schema_and_stores_the_protocol(store, proto_dir):
    conn = store.connection
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert conn.execute("PRAGMA busy_timeout").fetchone()[0] > 0
    assert store.schema_version == SCHEMA_VERSION == 1
    meta = store.meta()
    p = load_protocol(proto_dir / "paper.toml")
    assert meta["study_id"] == "vosapaper" and meta["protocol_hash"] == p.hash
    stored = conn.execute("SELECT role, relpath, content FROM protocol_files ORDER BY position").fetchall()
    assert stored[0] == ("protocol", "paper.toml", p.text)
    assert [r[1] for r in stored[1:]] == [f.relpath for f in p.files[1:]]
    assert stored[3][2] == (proto_dir / "scenes" / "shelving.toml").read_text()
    with pytest.raises(UserError, match="already exists"):
        StudyStore.create(store.path, p)


def test_open_works_from_the_stored_copy_when_not_verifying(store, proto_dir):
    store.enroll("P01")
    store.close()
    (proto_dir / "paper.toml").unlink()
    with StudyStore.open(store.path, verify=False) as again:
        assert again.protocol.hash == store.protocol.hash
        assert [p.code for p in again.participants()] == ["P01"]
    with pytest.raises(UserError, match="missing"):
        StudyStore.open(store.path)


def test_a_moved_study_folder_finds_its_protocol_by_relative_path(tmp_path, proto_dir, monkeypatch):
    import shutil

    lab = tmp_path / "lab"
    shutil.copytree(proto_dir, lab / "protocols")
    monkeypatch.chdir(lab)
    StudyStore.create("data/s.db", load_protocol("protocols/paper.toml")).close()
    shutil.move(lab, tmp_path / "moved")
    monkeypatch.chdir(tmp_path / "moved")
    with StudyStore.open("data/s.db") as s:
        assert s.protocol.path == (tmp_path / "moved" / "protocols" / "paper.toml").resolve()


def test_a_protocol_changed_after_enrollment_is_refused(store, proto_dir):
    store.enroll("P01")
    store.close()
    path = proto_dir / "paper.toml"
    path.write_text(path.read_text().replace("time_limit_s = 420", "time_limit_s = 400"))
    with pytest.raises(UserError) as info:
        StudyStore.open(store.path)
    msg = str(info.value)
    assert "paper.toml changed" in msg and "tasks.shelving.time_limit_s: 420 -> 400" in msg
    assert "1 enrolled participant" in msg and "\n" not in msg


def test_a_changed_scene_is_refused_naming_the_scene(store, proto_dir):
    store.enroll(None)
    store.close()
    scene = proto_dir / "scenes" / "pick_and_place.toml"
    scene.write_text(scene.read_text() + "\n# moved the can\n")
    with pytest.raises(UserError, match=r"scenes/pick_and_place\.toml changed .*formatting or comments"):
        StudyStore.open(store.path)


def test_a_changed_protocol_before_enrollment_is_taken_over(store, proto_dir):
    store.close()
    path = proto_dir / "paper.toml"
    path.write_text(path.read_text().replace("time_limit_s = 420", "time_limit_s = 400"))
    with StudyStore.open(store.path) as again:
        assert again.protocol.task("shelving").time_limit_s == 400
        assert again.meta()["protocol_hash"] == load_protocol(path).hash
        event = again.events()[-1]
        assert event.kind == "protocol_updated"
        assert "tasks.shelving.time_limit_s: 420 -> 400" in event.payload["changes"][0]
        assert again.protocol_replaced == tuple(event.payload["changes"])


def test_a_newer_schema_is_refused(store):
    store.close()
    conn = sqlite3.connect(store.path)
    conn.execute("PRAGMA user_version = 7")
    conn.close()
    with pytest.raises(UserError) as info:
        StudyStore.open(store.path)
    assert str(info.value) == (
        f"{store.path} has schema version 7; this vosa-study supports up to 1; upgrade vosa-study"
    )


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"", "is empty"), (b"this is not a database\n" * 50, "not an SQLite database"),
     (b"SQLite format 3\x00" + b"\x07" * 2000, "damaged or not a vosa-study database")],
)
def test_garbage_files_are_refused_and_left_untouched(tmp_path, content, match):
    path = tmp_path / "x.db"
    path.write_bytes(content)
    with pytest.raises(UserError, match=match):
        StudyStore.open(path)
    assert path.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.db"]


def test_a_foreign_sqlite_database_is_refused(tmp_path):
    path = tmp_path / "other.db"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()
    with pytest.raises(UserError, match="not a vosa-study one"):
        StudyStore.open(path)
    with pytest.raises(UserError, match="does not exist"):
        StudyStore.open(tmp_path / "missing.db")


def test_enrollment_codes_allocation_and_demographics(store):
    p1 = store.enroll(None, {"age": "25", "handedness": "Left", "gender": " woman "})
    p2 = store.enroll("S-07", simulated=True)
    p3 = store.enroll(None)
    assert (p1.code, p2.code, p3.code) == ("P01", "S-07", "P02")
    assert [p.index for p in store.participants()] == [0, 1, 2]
    assert store.participant("s-07").simulated and not store.participant("P01").simulated
    assert store.allocation("P01") == {
        "pick_and_place": ("teleop", "sag", "vosa"),
        "deceptive_grasping": ("vosa", "teleop", "sag"),
        "shelving": ("teleop", "vosa", "sag"),
    }
    assert store.allocation("P02") == p3.allocation
    demo = store.demographics("P01")
    assert (demo.age, demo.handedness, demo.gender, demo.robot_experience) == (25, "left", "woman", None)
    assert store.demographics("P02") is None
    with pytest.raises(UserError, match="already enrolled"):
        store.enroll("p01")
    with pytest.raises(UserError, match="never a name"):
        store.enroll("Alice")
    with pytest.raises(UserError, match="age"):
        store.enroll("P09", {"age": "twenty"})
    with pytest.raises(UserError, match="unknown key"):
        store.enroll("P09", {"name": "Bob"})
    assert len(store.participants()) == 3  # nothing half-enrolled
    with pytest.raises(UserError, match="no participant P42"):
        store.allocation("P42")


def test_codes_are_validated():
    for good in ("P01", "p1", "S-07", "pilot_3", "1"):
        assert validate_code(good) == good
    for bad in ("", "Alice", "P01\n", "P 01", "Ö1", "P" * 16 + "1", None, 7):
        with pytest.raises(UserError):
            validate_code(bad)


def test_steps_are_idempotent(store):
    store.enroll("P01")
    store.record_step_done("P01", "practice/1", {"attempt_id": 1})
    store.record_step_done("P01", "practice/1")
    store.record_step_done("p01", "task/pick_and_place/teleop/attempt")
    assert store.completed_steps("P01") == {"practice/1", "task/pick_and_place/teleop/attempt"}
    n = store.connection.execute("SELECT count(*) FROM steps").fetchone()[0]
    assert n == 2
    prog = store.progress("P01")
    assert (prog.steps_done, prog.steps_total) == (2, 4 + 3 * 7)
    assert prog.current_step == "practice/2"


def test_attempt_lifecycle_numbers_and_interruption(store):
    store.enroll("P01")
    a1 = store.begin_attempt("P01", "pick_and_place", "sag", started_at=100.0)
    store.finish_attempt(a1, "failure", "tipped: soup_can 62 deg", {"completion_time_s": 20.5, "input_magnitude": 90,
                                                                     "mode_switches": 3, "grasp_tries": 2})
    a2 = store.begin_attempt("P01", "pick_and_place", "sag", started_at=130.0)
    a3 = store.begin_attempt("P01", "teleop_grasp", "teleop", phase="practice")
    attempts = store.attempts("P01")
    assert [(a.id, a.attempt, a.phase, a.outcome) for a in attempts] == [
        (a1, 1, "task", "failure"), (a2, 2, "task", None), (a3, 1, "practice", None)
    ]
    first = attempts[0]
    assert (first.completion_time_s, first.input_magnitude, first.mode_switches) == (20.5, 90, 3)
    assert first.reason == "tipped: soup_can 62 deg" and first.extra == {"grasp_tries": 2}
    assert first.ended_at is not None
    assert store.mark_interrupted_attempts("P01") == [a2, a3]
    assert {a.outcome for a in store.attempts("P01")} == {"failure", "interrupted"}
    with pytest.raises(ValueError, match="already finished"):
        store.finish_attempt(a2, "success")
    with pytest.raises(ValueError, match="outcome"):
        store.finish_attempt(a1, "won")
    with pytest.raises(ValueError, match="unknown task"):
        store.begin_attempt("P01", "teleop_grasp", "teleop", phase="task")
    with pytest.raises(ValueError, match="unknown treatment"):
        store.begin_attempt("P01", "shelving", "magic")
    assert store.progress("P01").failures == 1 and store.progress("P01").interrupted == 2


def test_answers_upsert_and_preferences_unblind(store):
    store.enroll("P01")  # pick_and_place order: teleop, sag, vosa
    store.save_answer("P01", "pick_and_place", "sag", "trust", 3)
    store.save_answer("P01", "pick_and_place", "sag", "trust", 6)
    store.save_answer("P01", "pick_and_place", "vosa", "frustration", 1)
    answers = store.answers("P01")
    assert [(a.treatment, a.position, a.item, a.value) for a in answers] == [
        ("sag", 1, "trust", 6), ("vosa", 2, "frustration", 1)
    ]
    for bad in (0, 8, 3.0, True, "5"):
        with pytest.raises(ValueError):
            store.save_answer("P01", "pick_and_place", "sag", "trust", bad)
    with pytest.raises(ValueError, match="item"):
        store.save_answer("P01", "pick_and_place", "sag", "comfort", 4)
    store.save_preference("P01", "pick_and_place", "III", "the third felt smooth")
    store.save_preference("P01", "shelving", "none")
    prefs = {p.task: p for p in store.preferences("P01")}
    assert (prefs["pick_and_place"].preference, prefs["pick_and_place"].treatment) == ("III", "vosa")
    assert prefs["shelving"].treatment is None
    store.save_preference("P01", "pick_and_place", "I", "")
    assert store.preferences("P01")[0].treatment in ("teleop", "vosa")
    assert len(store.preferences()) == 2
    with pytest.raises(ValueError, match="preference"):
        store.save_preference("P01", "shelving", "IV")


def test_events(store):
    store.enroll("P01")
    store.log_event("P01", "note", {"text": "asked for water", "arr": np.arange(3)})
    store.log_event(None, "backup", {})
    kinds = [(e.participant, e.kind) for e in store.events()]
    assert kinds[-2:] == [("P01", "note"), (None, "backup")]
    assert store.events("P01")[-1].payload == {"text": "asked for water", "arr": [0, 1, 2]}


def _sample(i: int) -> dict:
    return {
        "time": i * 0.1,
        "ee_position": np.array([0.5, 0.1, 0.2]) + i,
        "u_h": np.array([1.0, 0.0, 0.0]),
        "u_r": np.array([0.0, 1.0, 0.0]),
        "u": np.array([0.2, 0.8, 0.0]),
        "alpha": 0.8,
        "predicted_index": i % 2,
        "predicted_goal": np.array([0.63, 0.31, 0.05]),
        "confidences": np.array([0.1, 0.9]),
        "phase": "grasping",
        "mode": "xy",
        "gripper_closed": i % 3 == 0,
        "goals": [[0.63, 0.31, 0.05], [0.61, 0.49, 0.05]],
        "note": "kept in extra",
    }


def test_trajectory_writer_batches_and_loses_nothing(store):
    store.enroll("P01")
    a = store.begin_attempt("P01", "pick_and_place", "vosa")
    writer = store.trajectory_writer(a, flush_interval_s=10.0)
    writer.batch_size = 400
    n = 2500
    for i in range(n):
        writer.append(_sample(i))
    store.record_intents(a, 0.3, [np.array([0.6, 0.3, 0.05]), np.array([0.6, 0.5, 0.05])])
    store.finish_attempt(a, "success", "", {"completion_time_s": 250.0})  # closes (flushes) the writer
    rows = store.trajectory(a)
    assert len(rows) == n and [r["seq"] for r in rows] == list(range(n))
    assert 6 <= writer.batches <= 8  # batched: ceil(2500 / 400) size-triggered commits plus the final one
    r = rows[1234]
    assert r["t"] == pytest.approx(123.4) and r["ee_x"] == pytest.approx(1234.5)
    assert (r["u_x"], r["u_y"], r["alpha"], r["predicted_index"]) == (0.2, 0.8, 0.8, 0)
    assert r["confidences"] == "[0.1,0.9]" and r["phase"] == "grasping" and r["mode"] == "xy"
    assert r["gripper_closed"] == 0 and rows[3]["gripper_closed"] == 1 and r["homing"] is None
    assert r["goals"] == "[[0.63,0.31,0.05],[0.61,0.49,0.05]]" and r["extra"] == '{"note":"kept in extra"}'
    intents = store.connection.execute("SELECT t, intents FROM intents WHERE attempt_id = ?", (a,)).fetchall()
    assert intents == [(0.3, '[{"position":[0.6,0.3,0.05]},{"position":[0.6,0.5,0.05]}]')]


def test_trajectory_writer_flushes_on_its_interval(store):
    store.enroll("P01")
    a = store.begin_attempt("P01", "pick_and_place", "vosa")
    with store.trajectory_writer(a, flush_interval_s=0.05) as writer:
        for i in range(10):
            writer.append(_sample(i))
        other = sqlite3.connect(store.path)
        deadline = time.monotonic() + 5
        seen = 0
        while time.monotonic() < deadline and seen < 10:
            time.sleep(0.02)
            seen = other.execute("SELECT count(*) FROM trajectory").fetchone()[0]
        other.close()
        assert seen == 10  # committed by the timer, before close
    with pytest.raises(RuntimeError, match="closed"):
        writer.append(_sample(11))


def test_trajectory_writer_reports_a_bad_sample(store):
    store.enroll("P01")
    a = store.begin_attempt("P01", "pick_and_place", "vosa")
    writer = store.trajectory_writer(a)
    with pytest.raises(KeyError):
        writer.append({"alpha": 0.1})
    writer.append({"time": "soon"})
    with pytest.raises(RuntimeError, match="failed"):
        writer.flush()
    store.finish_attempt(a, "success", "", {"completion_time_s": 3.0})  # the outcome survives the writer's failure
    attempt = store.attempts("P01")[0]
    assert attempt.outcome == "success" and "failed" in attempt.extra["trajectory_error"]
    assert store.events("P01")[-1].kind == "trajectory_write_failed"
    with pytest.raises(RuntimeError, match="failed"):  # and it keeps saying so
        writer.append({"time": 1.0})


def test_resolve_db_path(tmp_path):
    data = tmp_path / "data"
    with pytest.raises(UserError, match="no study database"):
        resolve_db_path(None, data)
    data.mkdir()
    (data / "a.db").write_bytes(b"")
    assert resolve_db_path(None, data) == data / "a.db"
    (data / "b.db").write_bytes(b"")
    with pytest.raises(UserError, match="several study databases"):
        resolve_db_path(None, data)
    assert resolve_db_path(tmp_path / "x.db", data) == tmp_path / "x.db"
