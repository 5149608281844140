"""Issue 24, items 3, 4, 6 and 11 (the pipe): user text is printed as written, never read as rich markup;
standard streams that are closed or cannot be written are refused before any work, so running the command
again never does it twice; a reader that stops reading is not an error."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from tests.hardening.support import one_line, vosa


def _codes(db: Path) -> list[str]:
    with sqlite3.connect(db) as conn:
        return [r[0] for r in conn.execute("SELECT code FROM participants ORDER BY enrollment_index")]


def _events(db: Path, kind: str) -> int:
    with sqlite3.connect(db) as conn:
        return int(conn.execute("SELECT count(*) FROM events WHERE kind = ?", (kind,)).fetchone()[0])


# -- item 4: markup --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("args, shown", [
    (["enroll", "[/]"], "[/]"),
    (["enroll", "[p01]"], "'[p01]'"),
    (["status", "--db", "[/]"], "[/]"),
])
def test_bracketed_user_text_in_an_error_is_printed_as_written(run_cli, study_db, args, shown):
    extra = [] if "--db" in args else ["--db", str(study_db)]
    code, _, err = run_cli(*args, *extra)
    assert code == 2
    assert shown in one_line(err) and "Traceback" not in err


def test_power_names_a_bracketed_n_as_written(run_cli, study_db):
    code, _, err = run_cli("power", str(study_db), "--out", "q", "--n", "[/]")
    assert code == 2 and "--n '[/]'" in one_line(err)


def test_a_protocol_titled_with_brackets_can_be_shown_by_status(run_cli, edit_protocol, tmp_path):
    protocol = edit_protocol("pilot-short.toml", 'title = "', 'title = "Study [/] one [bold]x[/bold] ')
    code, _, err = run_cli("init", str(protocol), "--db", "s.db")
    assert code == 0, err
    assert run_cli("enroll", "--db", "s.db")[0] == 0  # the table (titled with it) shows once someone is enrolled
    code, out, err = run_cli("status", "--db", "s.db")
    assert code == 0, err
    assert "Study [/] one [bold]x[/bold]" in out


def test_init_into_a_bracketed_folder_reports_what_it_created(run_cli, proto_dir, tmp_path):
    code, out, err = run_cli("init", str(proto_dir / "pilot-short.toml"), "--db", "[/]dir/x.db")
    assert code == 0, err
    assert "Created [/]dir/x.db" in out
    assert (tmp_path / "[/]dir" / "x.db").is_file()


def test_a_nan_in_a_list_is_named_in_the_message(run_cli, edit_protocol):
    protocol = edit_protocol("pilot-short.toml", "intent_offset_m = [0.025, 0.0, 0.0]",
                             "intent_offset_m = [nan, 0.0, 0.0]")  # "[nan, ..." reads as a style tag
    code, _, err = run_cli("init", str(protocol), "--db", "n.db")
    assert code == 2
    assert "got [nan, 0.0, 0.0]" in one_line(err)


# -- items 3 and 6: closed and unwritable streams ------------------------------------------------------------


@pytest.mark.parametrize("command", ["status", "audit", "enroll", "export"])
def test_a_closed_stdout_is_refused_before_any_work(study_db, tmp_path, command):
    before = _codes(study_db)
    args = [command, "--db", str(study_db)] + (["exp"] if command == "export" else [])
    proc = vosa(args, tmp_path, ">&-")
    assert proc.returncode == 2
    assert "standard output is closed" in one_line(proc.stderr)
    assert _codes(study_db) == before and not (tmp_path / "exp").exists()


def test_init_with_a_closed_stdout_creates_nothing(proto_dir, tmp_path):
    proc = vosa(["init", str(proto_dir / "pilot-short.toml"), "--db", "new.db"], tmp_path, ">&-")
    assert proc.returncode == 2 and "standard output is closed" in one_line(proc.stderr)
    assert not (tmp_path / "new.db").exists()


@pytest.mark.parametrize("command", ["init", "enroll", "backup", "export"])
def test_an_unwritable_stdout_is_refused_before_any_work_so_a_rerun_does_it_once(
        study_db, proto_dir, tmp_path, command):
    args = {"init": ["init", str(proto_dir / "pilot-short.toml"), "--db", "new.db"],
            "enroll": ["enroll", "--db", str(study_db)],
            "backup": ["backup", "copy.db", "--db", str(study_db)],
            "export": ["export", "exp", "--db", str(study_db)]}[command]
    before = _codes(study_db)
    proc = vosa(args, tmp_path, ">/dev/full")
    assert proc.returncode == 2
    line = one_line(proc.stderr)
    assert "standard output cannot be written" in line and "nothing was done" in line
    assert _codes(study_db) == before
    assert not any((tmp_path / name).exists() for name in ("new.db", "copy.db", "exp"))
    again = vosa(args, tmp_path)  # the advice followed: it runs once, now
    assert again.returncode == 0, again.stderr
    assert len(_codes(study_db)) == len(before) + (command == "enroll")


def test_enroll_ask_with_a_closed_stdin_enrolls_nobody(study_db, tmp_path):
    before = _codes(study_db)
    proc = vosa(["enroll", "P41", "--ask", "--db", str(study_db)], tmp_path, "<&-")
    assert proc.returncode == 2
    assert "standard input is closed" in one_line(proc.stderr)
    assert _codes(study_db) == before


def test_run_with_a_closed_stdin_starts_no_session(tmp_path, proto_dir):
    from tests.hardening.conftest import REPO

    db = tmp_path / "run.db"
    assert vosa(["init", str(REPO / "tests" / "study_run" / "data" / "run-short.toml"), "--db", str(db)],
                tmp_path).returncode == 0
    assert vosa(["enroll", "P01", "--db", str(db)], tmp_path).returncode == 0
    script = REPO / "tests" / "study_run" / "data" / "scripts"
    proc = vosa(["run", "P01", "--input", "scripted", "--script", str(script), "--db", str(db)], tmp_path, "<&-")
    assert proc.returncode == 2
    assert "standard input is closed" in one_line(proc.stderr)
    assert _events(db, "session_start") == 0


def test_a_reader_that_stops_reading_is_not_an_error(study_db, tmp_path):
    proc = vosa(["status", "--db", str(study_db)], tmp_path, pipe_to="true")
    assert proc.stdout.strip().splitlines()[-1] == "0", proc.stderr
    assert proc.stderr.strip() == ""


def test_a_report_lost_after_the_work_is_saved_says_so_and_not_to_run_again(study_db, tmp_path):
    """Should standard output fail after the check (a disk filling up meanwhile), the line says the work was
    saved: the advice to run the command again would enroll a second participant."""
    import subprocess
    import sys

    from tests.hardening.support import REPO

    code = ("import sys, study.terminal as t; t._unwritable = lambda fd: None; sys.argv = ['vosa-study', 'enroll', "
            f"'--db', {str(study_db)!r}]; from study.cli import main; main()")
    before = _codes(study_db)
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, stdout=full, stderr=subprocess.PIPE,
                              text=True, timeout=60, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2
    line = one_line(proc.stderr)
    assert "what the command did is saved, only its report is lost" in line and "run the command again" not in line
    assert len(_codes(study_db)) == len(before) + 1
