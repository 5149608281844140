"""Every command refuses a damaged or foreign database with one line and exit 2, and writes nothing.

Damage: truncations, pages overwritten with random bytes, a clobbered header, dropped tables, a foreign SQLite
file, text named .db, an empty file. Each damaged copy is run through every command that takes a database
(in process through the real entry point; a few through a real subprocess); the damaged file must be byte for
byte what it was, no output folder may appear, and the undamaged original must be untouched.
"""

from __future__ import annotations

import hashlib
import random
import shutil
import sqlite3
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.study_run.cli_driver import command

PAGE = 4096


def _truncate(by: int) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        data = path.read_bytes()
        path.write_bytes(data[: max(0, len(data) - by)])
    return damage


def _overwrite_page(index: int, seed: int) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        data = bytearray(path.read_bytes())
        page = index % (len(data) // PAGE)
        data[page * PAGE:(page + 1) * PAGE] = random.Random(seed).randbytes(PAGE)
        path.write_bytes(bytes(data))
    return damage


def _page_header_bytes(seed: int) -> Callable[[Path], None]:
    """Random bytes over a random b-tree page's header (every page of the copy is in use: it is vacuumed)."""
    def damage(path: Path) -> None:
        rng = random.Random(seed)
        data = bytearray(path.read_bytes())
        page = rng.randrange(1, len(data) // PAGE)
        data[page * PAGE:page * PAGE + 12] = rng.randbytes(12)
        path.write_bytes(bytes(data))
    return damage


def _sql(*statements: str) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        conn = sqlite3.connect(path)
        for statement in statements:
            conn.execute(statement)
        conn.commit()
        conn.close()
    return damage


def _replace(content: bytes) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        path.write_bytes(content)
    return damage


def _foreign(path: Path) -> None:
    path.unlink()
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE notes (text TEXT)")
    conn.commit()
    conn.close()


DAMAGES: dict[str, Callable[[Path], None]] = {
    "truncated-1000-bytes": _truncate(1000),
    "truncated-one-page": _truncate(PAGE),
    "truncated-to-half": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "truncated-to-the-header": lambda p: p.write_bytes(p.read_bytes()[:100]),
    "header-clobbered": lambda p: p.write_bytes(b"\0" * 100 + p.read_bytes()[100:]),
    **{f"page-{i}-random": _overwrite_page(i, i) for i in (1, 2, 3, 5, 8, 13, 21, 34, -1)},
    **{f"page-header-random-{s}": _page_header_bytes(s) for s in range(6)},
    **{f"dropped-{t}": _sql(f"DROP TABLE {t}") for t in ("answers", "attempts", "trajectory", "events", "locks",
                                                          "allocations", "protocol_files")},
    "dropped-meta": _sql("DROP TABLE meta"),
    "meta-emptied": _sql("DELETE FROM meta"),
    "schema-version-zero": _sql("PRAGMA user_version = 0"),
    "schema-version-from-the-future": _sql("PRAGMA user_version = 99"),
    "column-dropped": _sql("ALTER TABLE answers DROP COLUMN answered_at"),
    "foreign-sqlite-file": _foreign,
    "text-named-db": _replace(b"participant,task\nP01,grasp\n"),
    "empty-file": _replace(b""),
}


def _commands(db: str, script: Path) -> dict[str, list[str]]:
    return {
        "init": ["init", "protocols/pilot-short.toml", "--db", db],
        "enroll": ["enroll", "--db", db],
        "enroll-code": ["enroll", "P77", "--age", "30", "--db", db],
        "status": ["status", "--db", db],
        "audit": ["audit", "--db", db],
        "export": ["export", "out", "--db", db],
        "analyze": ["analyze", db, "--out", "res"],
        "run": ["run", "P01", "--db", db, "--input", "scripted", "--script", str(script)],
        "backup": ["backup", "copy.db", "--db", db],
        "pilot": ["pilot", "-n", "1", "--protocol", "protocols/pilot-short.toml", "--db", db, "--out", "pilot"],
    }


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else "absent"


@pytest.fixture(scope="module")
def vacuumed(template_db: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The template study vacuumed, so every page is in use and a damaged page is a damaged structure."""
    target = tmp_path_factory.mktemp("vacuumed") / "study.db"
    shutil.copy(template_db, target)
    conn = sqlite3.connect(target)
    conn.execute("VACUUM")
    conn.close()
    return target


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_every_command_refuses_a_damaged_database_in_one_line(damage, vacuumed, template_db, run_cli, proto_dir,
                                                             tmp_path):
    original = _digest(template_db)
    db = tmp_path / "data" / "study.db"
    db.parent.mkdir()
    shutil.copy(vacuumed, db)
    DAMAGES[damage](db)
    damaged = _digest(db)
    script = tmp_path / "reach.csv"
    script.write_text("0.0, stick=(0,-1)\n")
    for name, args in _commands(str(db), script).items():
        code, out, err = run_cli(*args, stdin="")
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 2, f"{name}: exit {code}\n{out}\n{err}"
        assert len(lines) == 1 and "Traceback" not in out + err, f"{name}: {err}"
        assert "study.db" in lines[0], f"{name} does not name the file: {lines[0]}"
        assert _digest(db) == damaged, f"{name} wrote to the damaged file"
        for made in ("out", "res", "copy.db", "pilot"):
            assert not (tmp_path / made).exists(), f"{name} left {made}"
        assert sorted(p.name for p in db.parent.iterdir()) == ["study.db"], f"{name} left files beside the db"
    assert _digest(template_db) == original


def test_the_refusal_says_what_to_do(vacuumed, run_cli, proto_dir, tmp_path):
    db = tmp_path / "study.db"
    shutil.copy(vacuumed, db)
    DAMAGES["page-2-random"](db)
    code, _, err = run_cli("status", "--db", str(db))
    assert code == 2 and "damaged" in err and "vosa-study backup" in err and "restore" in err


@pytest.mark.parametrize("args", [["status"], ["enroll"], ["export", "out"]])
def test_a_real_process_refuses_a_truncated_database_in_one_line(args, vacuumed, tmp_path):
    db = tmp_path / "study.db"
    shutil.copy(vacuumed, db)
    DAMAGES["truncated-1000-bytes"](db)
    before = _digest(db)
    result = subprocess.run([*command(), *args, "--db", str(db)], cwd=tmp_path, capture_output=True, text=True,
                            timeout=60)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert _digest(db) == before
