"""The machine's failures are one line naming the file and the cause, exit 2, and nothing confirmed is lost:
a full disk (a real small tmpfs when the tests run as root, SQLite's page limit and injected ENOSPC
otherwise), read-only media, odd paths (NUL byte, symbolic link loop, 5,000-deep nesting)."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import sqlite3
import subprocess
from pathlib import Path

import pytest

from study.storage import StudyStore


def _rows(db: Path, sql: str):
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


def test_a_full_database_is_one_line_and_keeps_what_was_confirmed(study_db):
    from study.storage import StorageError

    with StudyStore.open(study_db, verify=False) as store:
        pages = store.connection.execute("PRAGMA page_count").fetchone()[0]
        store.connection.execute(f"PRAGMA max_page_count = {pages}")  # the disk is full from here on
        with pytest.raises(StorageError, match="the disk is full") as info:
            for _ in range(200):
                store.log_event("P01", "note", {"text": "x" * 4000})
    assert "\n" not in str(info.value) and "pilotshort.db" in str(info.value)
    assert _rows(study_db, "PRAGMA integrity_check") == [("ok",)]
    assert _rows(study_db, "SELECT count(*) FROM participants") == [(4,)]


def test_analyze_on_a_full_disk_names_the_file_and_leaves_no_folder(run_cli, tidy_csv, tmp_path, monkeypatch):
    real = Path.write_bytes

    def full(self, data):
        if self.suffix == ".pdf":
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", full)
    code, _, err = run_cli("analyze", str(tidy_csv), "--out", "res")
    assert code == 2 and err.count("\n") == 1 and "the disk is full" in err and ".pdf" in err, err
    assert not [p for p in tmp_path.iterdir() if "res" in p.name]


@pytest.fixture
def tiny_disk(tmp_path):
    """A 2 MB tmpfs at tmp/disk (root only; skipped elsewhere)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)],
                                           capture_output=True).returncode != 0:
        pytest.skip("mounting a small tmpfs needs root")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(folder: Path) -> None:
    with contextlib.suppress(OSError), open(folder / "filler", "wb", buffering=0) as f:
        while True:
            f.write(b"\0" * 65536)


def test_a_real_full_disk_enroll_and_export_are_one_line_and_nothing_is_lost(run_cli, template_db, tiny_disk,
                                                                            proto_dir):
    db = tiny_disk / "study.db"
    shutil.copy(template_db, db)
    _fill(tiny_disk)
    for args in (["enroll", "P90", "--db", str(db)], ["export", str(tiny_disk / "out"), "--db", str(db)],
                 ["backup", str(tiny_disk / "copy.db"), "--db", str(db)]):
        code, out, err = run_cli(*args)
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in out + err, err
        assert "full" in err or "No space" in err, err
    (tiny_disk / "filler").unlink()
    assert _rows(db, "PRAGMA integrity_check") == [("ok",)]
    assert _rows(db, "SELECT count(*) FROM participants") == [(4,)]
    # No half-written export or copy; the database's own -wal / -shm may stay (they are part of it).
    assert {p.name for p in tiny_disk.iterdir()} <= {"study.db", "study.db-wal", "study.db-shm"}


def test_read_only_media_is_one_line(run_cli, template_db, tiny_disk, proto_dir):
    db = tiny_disk / "study.db"
    shutil.copy(template_db, db)
    subprocess.run(["mount", "-o", "remount,ro", str(tiny_disk)], check=True)
    code, out, err = run_cli("enroll", "P90", "--db", str(db))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in out + err, err
    assert "read-only" in err or "cannot be opened" in err, err
    code, out, err = run_cli("export", str(tiny_disk / "out"), "--db", str(template_db))
    assert code == 2 and err.count("\n") == 1 and "read-only" in err and "Traceback" not in out + err, err


def test_a_protocol_nested_5000_deep_is_one_line(run_cli, proto_dir, tmp_path):
    (proto_dir / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    code, _, err = run_cli("init", "protocols/deep.toml")
    assert code == 2 and err.count("\n") == 1 and "deep.toml" in err and "nested too deeply" in err, err
    assert not (tmp_path / "data").exists()


def test_a_protocol_behind_a_symbolic_link_loop_is_one_line(run_cli, proto_dir, tmp_path):
    os.symlink(tmp_path / "loop-b", tmp_path / "loop-a")
    os.symlink(tmp_path / "loop-a", tmp_path / "loop-b")
    code, _, err = run_cli("init", "loop-a")
    assert code == 2 and err.count("\n") == 1 and "loop-a" in err and "loop" in err.lower(), err


def test_a_scene_path_with_a_nul_byte_or_a_loop_is_one_line(run_cli, edit_protocol, proto_dir, tmp_path):
    os.symlink(proto_dir / "scenes" / "loop2.toml", proto_dir / "scenes" / "loop1.toml")
    os.symlink(proto_dir / "scenes" / "loop1.toml", proto_dir / "scenes" / "loop2.toml")
    for bad in ("scenes/sh\\u0000elving.toml", "scenes/loop1.toml"):
        edit_protocol("paper.toml", "scenes/shelving.toml", bad)
        code, out, err = run_cli("init", "protocols/variant.toml")
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in out + err, err
        assert "variant.toml" in err and "tasks.shelving.scene" in err, err
    assert not (tmp_path / "data").exists()

