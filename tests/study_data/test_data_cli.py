"""The admin commands through the real entry point: init, enroll, status, audit, export; bad input exits 2."""

from __future__ import annotations

import sqlite3

import pytest


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if "protocols" not in p.parts)


def test_init_enroll_status_audit_export(run_cli, proto_dir, tmp_path):
    code, out, err = run_cli("init", "protocols/paper.toml")
    assert code == 0, err
    assert "Created data/vosapaper.db for study 'vosapaper'" in out and "planned N = 18" in out
    # 4 practice tasks of 180 s (2 attempts each), 3 treatments x (300 + 180 + 420) s (3 attempts each)
    assert "13 attempted steps (4 practice, 9 task x treatment)" in out
    assert "add up to 57 min on first attempts and 159 min if every attempt allowed is used" in out
    code, out, _ = run_cli("enroll", "--age", "24", "--handedness", "right")
    assert code == 0 and "Enrolled P01 (participant 1 of 18 planned)" in out
    assert "teleop" not in out  # blinded unless asked
    code, out, _ = run_cli("enroll", "P07", "--show-allocation")
    assert code == 0 and "Treatment I" in out and "sag" in out
    code, out, _ = run_cli("status")
    assert code == 0
    assert "P01" in out and "P07" in out and "0/25" in out and "2 of 18 planned participants enrolled" in out
    assert "Practice 1 of 4 (teleop_grasp)" in out and "practice/1" not in out  # the step in the guide's words
    code, out, _ = run_cli("audit")
    assert code == 0
    assert "4 more participants complete the next balanced block (N = 6)" in out
    code, out, _ = run_cli("export", "out")
    assert code == 0 and "10 data files" in out
    assert (tmp_path / "out" / "data" / "study-vosapaper_table-measures_data.csv").is_file()


def test_status_hides_treatment_names_in_the_current_step(run_cli, proto_dir, tmp_path):
    from study.storage import StudyStore

    run_cli("init", "protocols/pilot-short.toml")
    run_cli("enroll", "P01")
    with StudyStore.open(tmp_path / "data" / "pilotshort.db") as s:
        s.record_step_done("P01", "practice/1")
        first = s.allocation("P01")["pick_and_place"][0]
    code, out, _ = run_cli("status")
    assert code == 0 and "1/8" in out and "pick_and_place, Treatment I, attempts" in out
    assert f"pick_and_place/{first}" not in out


def test_audit_of_a_balanced_block(run_cli, proto_dir):
    run_cli("init", "protocols/pilot-short.toml")
    for _ in range(6):
        assert run_cli("enroll")[0] == 0
    code, out, _ = run_cli("audit")
    assert code == 0 and "balanced:" in out and "flag:" not in out


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("planned_n = 18", "planned_n = = 18", "(file): expected valid TOML"),
        ("time_limit_s = 420", 'time_limit_s = "ten"', "tasks.shelving.time_limit_s: expected a number > 0"),
        ("speed_m_s = 0.05", "speed_m_s = 0.05\nspeeed = 1", "speeed: expected no such key"),
        ("scenes/shelving.toml", "scenes/missing.toml", "tasks.shelving.scene: expected a scene file"),
    ],
)
def test_init_with_a_bad_protocol_exits_2_with_one_line_and_writes_nothing(
    run_cli, edit_protocol, tmp_path, old, new, needle
):
    edit_protocol("paper.toml", old, new)
    before = _files(tmp_path)
    code, out, err = run_cli("init", "protocols/variant.toml")
    assert code == 2
    assert err.count("\n") == 1 and "variant.toml" in err and needle in err, err
    assert "Traceback" not in err + out
    assert _files(tmp_path) == before  # no database, no data/ folder


def test_errors_at_the_edges_exit_2_with_one_line(run_cli, proto_dir, tmp_path):
    assert run_cli("status")[0] == 2  # no database yet
    run_cli("init", "protocols/paper.toml")
    code, _, err = run_cli("init", "protocols/paper.toml")
    assert code == 2 and "already exists" in err
    for args in (("enroll", "Alice"), ("enroll", "P01", "--age", "old"), ("enroll", "P01", "--handedness", "both")):
        code, out, err = run_cli(*args)
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, (args, err)
    code, out, _ = run_cli("status")
    assert "0 of 18 planned participants enrolled" in out  # the refused enrollments wrote nothing
    conn = sqlite3.connect(tmp_path / "data" / "vosapaper.db")
    conn.execute("PRAGMA user_version = 7")
    conn.close()
    code, _, err = run_cli("status")
    assert code == 2 and err.count("\n") == 1
    assert "has schema version 7; this vosa-study supports up to 1; upgrade vosa-study" in err
    (tmp_path / "data" / "vosapaper.db").write_bytes(b"garbage" * 100)
    for cmd in ("status", "audit", "enroll"):
        code, _, err = run_cli(cmd)
        assert code == 2 and "not an SQLite database" in err
    (tmp_path / "data" / "second.db").write_bytes(b"")
    code, _, err = run_cli("status")
    assert code == 2 and "several study databases" in err
    code, _, err = run_cli("status", "--db", "data/second.db")
    assert code == 2 and "is empty" in err


def test_enroll_ask_reasks_until_valid_on_a_pipe(run_cli, proto_dir, tmp_path):
    from study.storage import StudyStore

    run_cli("init", "protocols/paper.toml")
    # age: "x" refused, then 33; gender skipped; handedness "both" refused, then Left; robot 9 refused, then 4.
    code, out, err = run_cli("enroll", "P05", "--ask", "--game-experience", "6",
                             stdin="x\n33\n\nboth\nLeft\n9\n4\n")
    assert code == 0, err
    assert out.count("please try again") == 3 and "Enrolled P05" in out
    with StudyStore.open(tmp_path / "data" / "vosapaper.db") as s:
        d = s.demographics("P05")
    assert (d.age, d.gender, d.handedness, d.robot_experience, d.game_experience) == (33, None, "left", 4, 6)
    code, _, err = run_cli("enroll", "P06", "--ask", stdin="40\n")
    assert code == 2 and "input ended" in err
    with StudyStore.open(tmp_path / "data" / "vosapaper.db") as s:
        assert [p.code for p in s.participants()] == ["P05"]


def test_the_default_database_skips_a_pilots(run_cli, proto_dir, tmp_path):
    """After ``make pilot`` data/ holds the pilot's database: the lab's own study stays the default."""
    from study.pilot import prepare_pilot
    from study.storage import is_pilot_db

    pilot = tmp_path / "data" / "vosapaper_pilot.db"
    prepare_pilot(pilot, proto_dir / "paper.toml", participants=1, seed=0)
    assert is_pilot_db(pilot)
    code, _, err = run_cli("status")
    assert code == 2 and "no study database under data/" in err
    assert "data/vosapaper_pilot.db: a simulated pilot's" in err
    assert run_cli("init", "protocols/paper.toml")[0] == 0
    assert not is_pilot_db(tmp_path / "data" / "vosapaper.db")
    code, out, err = run_cli("enroll")
    assert code == 0 and "Enrolled P01" in out and "in data/vosapaper.db" in out, err
    code, out, _ = run_cli("status")
    assert code == 0 and "data/vosapaper.db: 1 of 18" in out
    code, out, _ = run_cli("status", "--db", str(pilot))  # a pilot is still there for whoever names it
    assert code == 0 and "vosapaper_pilot.db: 1 of 18" in out
    assert run_cli("init", "protocols/pilot-short.toml")[0] == 0  # two studies: ambiguous, said so
    code, _, err = run_cli("status")
    assert code == 2 and "several study databases" in err and "vosapaper_pilot" not in err


def test_status_and_audit_show_an_aborted_participant_as_aborted(run_cli, proto_dir, tmp_path):
    from study.session import ABORTED_STEP
    from study.storage import StudyStore

    run_cli("init", "protocols/pilot-short.toml")
    run_cli("enroll", "P01")
    run_cli("enroll", "P02")
    with StudyStore.open(tmp_path / "data" / "pilotshort.db") as s:
        s.record_step_done("P01", "practice/1")
        s.record_step_done("P01", ABORTED_STEP, {"step": "task/pick_and_place/x/attempt"})
    code, out, _ = run_cli("status")
    assert code == 0
    p01 = next(line for line in out.splitlines() if "P01" in line)
    assert "1/8" in p01 and "ABORTED at pick_and_place, Treatment I, attempts" in p01
    p02 = next(line for line in out.splitlines() if "P02" in line)
    assert "Practice 1 of 1 (teleop_grasp)" in p02 and "ABORTED" not in p02
    assert "0 complete, 1 aborted (P01)." in out
    assert "an abort keeps the participant's data so far and their place in the design" in out
    code, out, _ = run_cli("audit")
    assert code == 0 and "flag:" not in out
    assert "block in progress: N = 2: 2 of the 6 rows" in out and "4 more participants" in out
    assert "aborted: P01 (pick_and_place " in out


def test_enroll_says_so_when_it_takes_over_a_protocol_changed_before_the_first_enrollment(run_cli, proto_dir):
    assert run_cli("init", "protocols/paper.toml")[0] == 0
    path = proto_dir / "paper.toml"
    path.write_text(path.read_text().replace("time_limit_s = 420", "time_limit_s = 400"))
    code, out, err = run_cli("enroll")
    assert code == 0, err
    assert "note: protocols/paper.toml changed since the study was created (tasks.shelving.time_limit_s: 420 -> 400)" \
        in out and "protocol_updated event" in out and "Enrolled P01" in out
    code, out, _ = run_cli("enroll")
    assert code == 0 and "note:" not in out  # taken over once
