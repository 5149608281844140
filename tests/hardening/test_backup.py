"""``vosa-study backup``: a consistent copy through SQLite's online backup, safe while a session writes, and it
holds what is still in the -wal file."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import pytest

from study.storage import StudyStore


def _rows(path, sql):
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


def test_backup_while_a_writer_commits_holds_every_row_committed_before_it(study_db, tmp_path):
    stop = threading.Event()
    committed: list[int] = []

    def writer():
        with StudyStore.open(study_db, verify=False) as store:
            while not stop.is_set():
                committed.append(store.log_event("P01", "note", {"text": "x" * 2000}))

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        while len(committed) < 50:
            time.sleep(0.01)
        with StudyStore.open(study_db, verify=False) as store:
            before = committed[-1]
            copy = store.backup(tmp_path / "copy.db", pages_per_step=4)  # small steps: commits land in between
    finally:
        stop.set()
        thread.join()
    assert _rows(copy, "PRAGMA integrity_check") == [("ok",)]
    ids = {r[0] for r in _rows(copy, "SELECT id FROM events")}
    assert set(range(1, before + 1)) <= ids  # every event committed before the backup began
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("copy")) == ["copy.db"]  # no -wal
    with StudyStore.open(copy, verify=False) as restored:  # the copy passes the gate: it is a whole study
        assert len(restored.participants()) == 4


def test_backup_includes_what_is_only_in_the_wal(study_db, tmp_path, run_cli):
    # A writer that never checkpoints (as after a crash): the rows live in the -wal only.
    conn = sqlite3.connect(study_db, isolation_level=None)
    conn.execute("PRAGMA wal_autocheckpoint = 0")
    conn.execute("INSERT INTO events (code, at, kind, payload) VALUES ('P01', 'now', 'only_in_wal', '{}')")
    assert (study_db.parent / (study_db.name + "-wal")).stat().st_size > 0
    code, out, err = run_cli("backup", "bk.db", "--db", str(study_db))
    conn.close()
    assert code == 0, err
    assert "Backed up" in out
    assert _rows(tmp_path / "bk.db", "SELECT kind FROM events WHERE kind = 'only_in_wal'") == [("only_in_wal",)]


def test_backup_into_a_folder_names_the_copy_and_never_replaces_a_file(study_db, tmp_path, run_cli):
    (tmp_path / "usb").mkdir()
    code, _, _ = run_cli("backup", "usb", "--db", str(study_db))
    assert code == 0
    [copy] = list((tmp_path / "usb").iterdir())
    assert copy.name.startswith("pilotshort-") and copy.suffix == ".db"
    (tmp_path / "taken.db").write_text("mine")
    code, _, err = run_cli("backup", "taken.db", "--db", str(study_db))
    assert code == 2 and "already exists" in err and (tmp_path / "taken.db").read_text() == "mine"


def test_a_backup_removes_what_a_killed_backup_left_and_keeps_a_live_ones(study_db, tmp_path, run_cli):
    """A backup killed mid-copy leaves its temporary copy beside the destination; the next backup to that name
    deletes it (its process is gone) but never a temporary copy of a backup still running (a live pid)."""
    import os
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = [tmp_path / f".bk.db.{dead_pid}.backup-tmp", tmp_path / f".bk.db.{dead_pid}.backup-tmp-journal"]
    for path in stale:
        path.write_bytes(b"half a copy")
    live = tmp_path / f".bk.db.{os.getppid()}.backup-tmp"  # a process that is certainly alive
    live.write_bytes(b"being written")
    mine = tmp_path / ".bk.db.notes"
    mine.write_text("the user's")
    code, _, err = run_cli("backup", "bk.db", "--db", str(study_db))
    assert code == 0, err
    assert not any(p.exists() for p in stale)
    assert live.read_bytes() == b"being written" and mine.read_text() == "the user's"
    assert _rows(tmp_path / "bk.db", "PRAGMA integrity_check") == [("ok",)]


def _entries(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if "protocols" not in p.parts)


@pytest.mark.parametrize(
    ("dest", "needle"),
    [
        ("usb/", "usb/: no such folder (is the disk mounted?)"),  # the stick not mounted: the folder is missing
        ("usb", "usb: no such folder, and not a .db file name"),  # without the slash: never a file named usb
        ("stick/day3.db", "the folder stick does not exist (is the disk mounted?)"),
    ],
)
def test_a_missing_folder_is_refused_in_one_line_and_nothing_is_written(study_db, tmp_path, run_cli, dest, needle):
    before = _entries(tmp_path)
    code, out, err = run_cli("backup", dest, "--db", str(study_db))
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert "Backed up" not in out
    assert _entries(tmp_path) == before


def test_a_new_file_in_an_existing_folder_is_the_copy_and_the_hint_is_the_whole_restore(study_db, tmp_path, run_cli):
    (tmp_path / "backups").mkdir()
    code, out, err = run_cli("backup", "backups/vosapaper-day3.db", "--db", str(study_db))
    assert code == 0, err
    assert _rows(tmp_path / "backups" / "vosapaper-day3.db", "PRAGMA integrity_check") == [("ok",)]
    assert f"Backed up {study_db} to backups/vosapaper-day3.db: 4 participants, 4 attempts." in out
    # The guide's procedure: the -wal and -shm go away with the damaged .db, then the copy comes back.
    assert f"move {study_db} together with {study_db}-wal and {study_db}-shm" in out
    assert f"copy backups/vosapaper-day3.db to {study_db}" in out
    assert out.index("-wal and") < out.index("copy backups")
    assert "same disk" in err  # tmp/backups is on the study's own disk: said, since the guide asks for another


def test_a_folder_on_another_disk_gets_no_warning(study_db, tmp_path, run_cli, monkeypatch):
    from study.commands import backup as command

    usb = tmp_path / "usb"
    usb.mkdir()
    real = command.disk_of
    monkeypatch.setattr(command, "disk_of", lambda p: -1 if Path(p).resolve() == usb else real(p))  # a stick
    code, out, err = run_cli("backup", "usb/", "--db", str(study_db))
    assert code == 0 and "Backed up" in out and "same disk" not in err, err
