"""Issue 24, item 1: a database whose frozen protocol or scenes no longer match their stored hashes is refused
on every open, and ``vosa-study check-db`` says what is damaged, one line per finding."""

from __future__ import annotations

import os
import shutil
import sqlite3
from pathlib import Path

import pytest

from tests.hardening.support import one_line

SCENE = "scenes/practice_sag_wrong_oracle.toml"


@pytest.fixture(scope="module")
def paper_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh study of the paper's protocol (the stored scene the issue found cut short is its last row)."""
    from study.protocol import load_protocol
    from study.storage import StudyStore
    from tests.hardening.conftest import REPO

    db = tmp_path_factory.mktemp("paper") / "paper.db"
    StudyStore.create(db, load_protocol(REPO / "protocols" / "paper.toml")).close()
    return db


def _copy(db: Path, tmp_path: Path) -> Path:
    target = tmp_path / db.name
    shutil.copy(db, target)
    return target


def test_a_database_cut_short_is_refused_by_every_command(run_cli, paper_db, tmp_path):
    db = _copy(paper_db, tmp_path)
    os.truncate(db, db.stat().st_size - 1000)
    with sqlite3.connect(db) as conn:  # what made it pass before: SQLite's own checks find nothing
        assert conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    for args in (["enroll"], ["status"], ["export", "exp"], ["audit"]):
        code, _, err = run_cli(*args, "--db", str(db))
        assert code == 2, (args, err)
        line = one_line(err)
        assert f"the stored scene {SCENE} no longer matches its sha256" in line and "check-db" in line
    assert not (tmp_path / "exp").exists()
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT count(*) FROM participants").fetchone() == (0,)


def test_check_db_says_what_is_damaged_one_line_each(run_cli, paper_db, tmp_path):
    db = _copy(paper_db, tmp_path)
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE protocol_files SET content = content || '# edited' WHERE relpath = ?", (SCENE,))
        conn.execute("UPDATE protocol_files SET content = replace(content, 'title', 'titel') WHERE role = 'protocol'")
        conn.execute("UPDATE meta SET value = 'abc' WHERE key = 'protocol_hash'")
        conn.execute("INSERT INTO allocations VALUES ('P99', 't', 0, 'vosa')")  # foreign keys are off here
    code, out, err = run_cli("check-db", "--db", str(db))
    assert code == 1
    lines = out.splitlines()
    assert len(lines) == 4, out
    assert any(f"the stored scene {SCENE} no longer matches" in line for line in lines)
    assert any("the stored protocol paper.toml no longer matches" in line for line in lines)
    assert any("the stored protocol hash abc does not match" in line for line in lines)
    assert any("table allocations" in line and "participants" in line for line in lines)
    assert "4 finding(s)" in err


def test_check_db_on_a_sound_study_says_ok(run_cli, study_db):
    code, out, _ = run_cli("check-db", "--db", str(study_db))
    assert code == 0 and "ok" in one_line(out)


def test_check_db_reports_sqlites_own_findings(run_cli, paper_db, tmp_path):
    db = _copy(paper_db, tmp_path)
    with open(db, "r+b") as f:  # the third page (an index of meta): its cell offsets out of range
        f.seek(2 * 4096 + 8)
        f.write(b"\xff" * 200)
    code, out, _ = run_cli("check-db", "--db", str(db))
    assert code == 1
    assert out.splitlines() and all("sqlite integrity_check" in line for line in out.splitlines()), out
