"""Connections to the study database and the one gate every command opens it through.

``open_checked`` refuses, before anything is written, a file that is missing, not SQLite, damaged
(``quick_check``), of another schema or not ours; ``transaction`` turns SQLite's failures (disk full,
read-only, busy) into one line (``StorageError``) naming the file."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sqlite3
from collections.abc import Iterator
from pathlib import Path

from study.errors import UserError
from study.signals import process_alive
from study.storage.integrity import hash_findings, refuse_damaged
from study.storage.schema import (
    EXPECTED_COLUMNS,
    SCHEMA_VERSION,
    migrate,
)
from study.storage.values import display_path

BUSY_TIMEOUT_MS = 10_000


_SQLITE_MAGIC = b"SQLite format 3\x00"


class StorageError(UserError):
    """The study database cannot be read or written (damaged, disk full, read-only, busy): one line naming the
    file, the cause and what to do; what was confirmed before stays stored."""


def connect(path: Path, check_same_thread: bool = True) -> sqlite3.Connection:
    """A connection in autocommit mode (transactions are explicit) with the durability pragmas set."""
    conn = sqlite3.connect(
        str(path), timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None, check_same_thread=check_same_thread
    )
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA synchronous = FULL")
    return conn


@contextlib.contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """BEGIN IMMEDIATE ... COMMIT: the write lock is taken up front, so a busy database waits, never deadlocks."""
    try:
        conn.execute("BEGIN IMMEDIATE")
    except sqlite3.Error as exc:
        raise refusal(_db_name(conn), exc) from None
    except BaseException:
        # Ctrl-C (or SIGTERM) raised just after BEGIN returned: an open transaction would refuse every later
        # write on this connection ("cannot start a transaction within a transaction").
        _roll_back(conn)
        raise
    try:
        yield conn
        conn.execute("COMMIT")
    except sqlite3.IntegrityError:
        _roll_back(conn)
        raise
    except sqlite3.Error as exc:
        # A full disk or a read-only file shows at the write or at COMMIT; the transaction is undone whole.
        _roll_back(conn)
        raise refusal(_db_name(conn), exc) from None
    except BaseException:
        _roll_back(conn)
        raise


def _roll_back(conn: sqlite3.Connection) -> None:
    """Undo the open transaction, if any (with none, SQLite's "no transaction is active" is no news)."""
    with contextlib.suppress(sqlite3.Error):
        conn.execute("ROLLBACK")


_RESTORE = "restore the latest backup (made with `vosa-study backup DEST`) and keep this file for inspection"


def refusal(shown: str, exc: sqlite3.Error) -> StorageError:
    """One line for an SQLite error on the study database: the file, the cause, what to do."""
    text = str(exc)
    low = text.lower()
    if "i/o error" in low and _nearly_full(shown):
        low = "disk is full"  # SQLite reports a -wal or -shm it cannot grow as an I/O error
    if "disk is full" in low or "no space" in low:
        return StorageError(f"{shown}: the disk is full (sqlite: {text}); free some space and run the command "
                            "again: everything confirmed before is kept")
    if "readonly" in low or "read-only" in low:
        return StorageError(f"{shown}: the file or its folder is read-only (sqlite: {text}); give write "
                            "permission (or copy the study to writable storage) and run the command again")
    if "unable to open" in low or "cannot open" in low:
        return StorageError(f"{shown}: cannot be opened (sqlite: {text}); check the permissions of the file, its "
                            "-wal and -shm files and its folder")
    if "locked" in low or "busy" in low:
        return StorageError(f"{shown}: busy (sqlite: {text}); another process holds it: wait, then run again")
    if "i/o error" in low:
        return StorageError(f"{shown}: the storage failed to read or write (sqlite: {text}); check the disk")
    return StorageError(f"{shown} is damaged or not a vosa-study database (sqlite: {text}); nothing was "
                        f"written: {_RESTORE}")


def built_as(db_path: Path, tmp: Path, exc: StorageError | sqlite3.Error) -> StorageError:
    """A failure while a new database was built under its temporary name ``tmp``, named as ``db_path``, the
    file the user asked for (the build file is gone by the time they read the line)."""
    shown = display_path(db_path)
    if isinstance(exc, sqlite3.Error):
        return refusal(shown, exc)
    return StorageError(str(exc).replace(display_path(tmp), shown).replace(str(tmp), shown))


def _nearly_full(shown: str) -> bool:
    try:
        return shutil.disk_usage(Path(shown).parent).free < 1_000_000
    except (OSError, ValueError):
        return False


def _db_name(conn: sqlite3.Connection) -> str:
    """The connection's main database file, as shown to the user (for error lines)."""
    try:
        row = conn.execute("PRAGMA database_list").fetchone()
        return display_path(Path(row[2])) if row and row[2] else "the study database"
    except sqlite3.Error:
        return "the study database"


def open_checked(db_path: Path) -> sqlite3.Connection:
    """The one gate every command opens a study database through.

    Checks, before anything is written: the file exists and is readable, starts with SQLite's header, passes
    SQLite's ``quick_check`` (page structure, cheap), has a schema version this vosa-study supports, holds
    every table and column of our schema plus the study's metadata, and its frozen protocol and scenes still
    match their stored hashes (``study.storage.integrity``). Anything else is refused with one line
    (UserError) naming the file, the cause and what to do.
    """
    shown = display_path(db_path)
    try:
        if not db_path.exists():
            raise UserError(
                f"{shown} does not exist: create the study with `vosa-study init PROTOCOL`, or pass --db PATH"
            )
        if not db_path.is_file():
            raise UserError(f"{shown} is not a file: expected a vosa-study database")
        with open(db_path, "rb") as f:
            header = f.read(len(_SQLITE_MAGIC))
    except OSError as exc:
        raise UserError(f"{shown} cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:  # a NUL byte in the path
        raise UserError(f"{shown!r} is not a usable path ({exc})") from None
    if header != _SQLITE_MAGIC:
        what = "empty" if not header else "not an SQLite database"
        raise UserError(f"{shown} is {what}: expected a vosa-study database made by `vosa-study init`; "
                        f"if it was one, {_RESTORE}")
    conn: sqlite3.Connection | None = None
    companions = [Path(f"{db_path}{suffix}") for suffix in ("-wal", "-shm")]
    made = [p for p in companions if not p.exists()]
    try:
        conn = connect(db_path)
        problems = [r[0] for r in conn.execute("PRAGMA quick_check(3)")]
        if problems != ["ok"]:
            found = " ".join(" ".join(problems).replace("*** in database main ***", "").split())
            raise UserError(f"{shown} is damaged (sqlite quick_check: {found[:200]}); nothing was written: {_RESTORE}")
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise UserError(
                f"{shown} has schema version {version}; this vosa-study supports up to {SCHEMA_VERSION}; "
                "upgrade vosa-study"
            )
        if version == 0:
            raise UserError(f"{shown} is an SQLite database but not a vosa-study one (no schema version)")
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"meta", "protocol_files", "participants"} <= tables:
            raise UserError(f"{shown} is not a vosa-study database (tables missing: schema version {version})")
        if version < SCHEMA_VERSION:
            migrate(conn, version)
        for table, columns in EXPECTED_COLUMNS.items():
            have = tuple(r[1] for r in conn.execute(f"PRAGMA table_info({table})"))
            if have != columns:
                what = "is missing" if not have else "has other columns than expected"
                raise UserError(f"{shown} is damaged: its table {table} {what}; nothing was written: {_RESTORE}")
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        missing = [k for k in ("study_id", "protocol_hash", "protocol_path") if not meta.get(k)]
        if missing:
            raise UserError(f"{shown} is damaged: its metadata lack {', '.join(missing)}; nothing was written: "
                            f"{_RESTORE}")
        findings = hash_findings(conn)  # what quick_check cannot see: a frozen text cut short reads as zeros
        if findings:
            raise refuse_damaged(shown, findings, _RESTORE)
    except BaseException as exc:
        if conn is not None:
            conn.close()
        remove_unused_companions(made)
        if isinstance(exc, sqlite3.Error):
            raise refusal(shown, exc) from None
        raise
    return conn


def remove_stale_builds(db_path: Path) -> None:
    """Delete what a killed ``init`` left beside ``db_path``: its half-built ``.<name>.<pid>.tmp`` file (and its
    -wal / -shm) when process <pid> is gone. Never the database itself: only that exact temporary name."""
    pattern = re.compile(rf"\.{re.escape(db_path.name)}\.(\d+)\.tmp(-wal|-shm|-journal)?")
    with contextlib.suppress(OSError):
        for entry in db_path.parent.iterdir():
            match = pattern.fullmatch(entry.name)
            if match and int(match.group(1)) != os.getpid() and not process_alive(int(match.group(1))):
                with contextlib.suppress(OSError):
                    entry.unlink()


def remove_unused_companions(companions: list[Path]) -> None:
    """Delete the -wal / -shm files that opening a refused database created: they hold nothing (a -wal of
    zero bytes), so a refusal leaves the folder as it was."""
    wal = [p for p in companions if p.name.endswith("-wal")]
    if any(p.exists() and p.stat().st_size > 0 for p in wal):
        return
    for p in companions:
        with contextlib.suppress(OSError):
            p.unlink()
