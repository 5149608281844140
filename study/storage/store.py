"""``StudyStore``: the only writer of study data (see the package docstring for the API).

Creating and opening a study database and checking its protocol live here; the store's other parts, one idea
a module, are mixed in: ``enrollment`` (participants, allocations, demographics), ``locks`` (one process per
participant), ``attempts`` (steps, attempts, trajectories, intents), ``answers`` (Likert answers,
preferences), ``events`` (the event log) and ``backup`` (an online copy). ``base`` declares the state they
share.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from pathlib import Path

from study.config_file import diff_keys
from study.errors import UserError, environment_error
from study.protocol import Protocol, ProtocolFile, load_protocol, parse_protocol, sha256_hex
from study.storage.answers import AnswerRecords
from study.storage.attempts import AttemptRecords
from study.storage.backup import Backups
from study.storage.events import EventLog
from study.storage.gate import (
    BUSY_TIMEOUT_MS,
    StorageError,
    built_as,
    connect,
    open_checked,
    remove_stale_builds,
    transaction,
)
from study.storage.locks import ParticipantLocks
from study.storage.records import Progress
from study.storage.schema import (
    migrate,
)
from study.storage.trajectory import TrajectoryWriter
from study.storage.values import display_path, now_iso, to_json

DATA_DIR = Path("data")


def default_db_path(study_id: str, data_dir: Path = DATA_DIR) -> Path:
    """Where a study's database lives by default: ``data/<study_id>.db`` (relative to the working directory)."""
    return Path(data_dir) / f"{study_id}.db"


PILOT_EVENT = "pilot_started"  # the event a pilot's database stores its seed and population in (study.pilot)


def is_pilot_db(path: Path) -> bool:
    """Whether ``path`` is a simulated pilot's database (``vosa-study pilot``, which stores its seed and
    population as a ``pilot_started`` event). Only read; a file that cannot be read as one is no pilot's."""
    try:
        # Read-write but never created (mode=rw): a read-only connection to a WAL database leaves its -wal and
        # -shm behind, where the last ordinary connection to close removes them.
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=rw", uri=True, timeout=BUSY_TIMEOUT_MS / 1000)
    except (sqlite3.Error, ValueError):
        return False
    try:
        return conn.execute("SELECT 1 FROM events WHERE kind = ? LIMIT 1", (PILOT_EVENT,)).fetchone() is not None
    except sqlite3.Error:
        return False
    finally:
        conn.close()


def resolve_db_path(db: Path | str | None, data_dir: Path = DATA_DIR) -> Path:
    """The database a command uses: ``--db`` when given, else the only study ``*.db`` under ``data/``.

    Pilots' databases (``is_pilot_db``; ``make pilot`` leaves ``data/vosapaper_pilot.db``) are skipped, so a
    pilot never makes the lab's own study ambiguous; pass ``--db`` to use one. UserError when there is no study
    database (run ``vosa-study init``) or several (pass ``--db``).
    """
    if db is not None:
        return Path(db)
    found = sorted(Path(data_dir).glob("*.db"))
    pilots = [c for c in found if is_pilot_db(c)]
    candidates = [c for c in found if c not in pilots]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        skipped = ""
        if pilots:
            names = ", ".join(str(c) for c in pilots)
            skipped = f" ({names}: a simulated pilot's, which the default skips)"
        raise UserError(
            f"no study database under {data_dir}/{skipped}: create one with `vosa-study init PROTOCOL`, "
            "or pass --db PATH"
        )
    names = ", ".join(str(c) for c in candidates)
    raise UserError(f"several study databases under {data_dir}/ ({names}): pass --db PATH to choose one")


class StudyStore(AttemptRecords, AnswerRecords, EventLog, ParticipantLocks, Backups):
    """One study's SQLite database. Create with ``create``, open with ``open``; close with ``close`` or ``with``.

    Attributes: ``path`` (the database file), ``protocol`` (the study's Protocol: the file on disk, checked
    against the stored copy, or the stored copy itself when opened with ``verify=False``), ``connection``
    (the main-thread sqlite3 connection; read-only use by export and analysis).
    """

    def __init__(self, path: Path, conn: sqlite3.Connection, protocol: Protocol) -> None:
        self.path = path
        self.connection = conn
        self.protocol = protocol
        # What changed when ``open`` replaced the stored protocol by a file changed before the first enrollment
        # (one phrase per file; empty when nothing was replaced), for the command to tell the experimenter.
        self.protocol_replaced: tuple[str, ...] = ()
        self._writers: dict[int, TrajectoryWriter] = {}

    # -- creating and opening ------------------------------------------------------------------------------

    @classmethod
    def create(cls, db_path: Path | str, protocol: Protocol) -> StudyStore:
        """Create the study database for ``protocol`` at ``db_path`` (parent folders made) and open it.

        Stores the protocol's hash, its text and every scene file's text. The file appears complete or not at
        all: it is built under a temporary name and linked into place. UserError if ``db_path`` exists.
        """
        db_path = Path(db_path)
        if db_path.exists():
            raise UserError(f"{display_path(db_path)} already exists: open it, or pass another --db PATH")
        try:
            db_path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise environment_error(exc, display_path(db_path.parent)) from None
        remove_stale_builds(db_path)
        tmp = db_path.with_name(f".{db_path.name}.{os.getpid()}.tmp")
        contents: list[str | None] = []
        for f in protocol.files:
            if f.role == "weights":
                contents.append(None)
                continue
            data = (f.text if f.text is not None else protocol.text).encode("utf-8")
            if sha256_hex(data) != f.sha256:
                raise UserError(f"{display_path(f.path)} changed while the study was being created; run init again")
            contents.append(data.decode("utf-8"))
        try:
            conn = connect(tmp)
            try:
                conn.execute("PRAGMA journal_mode = WAL")
                migrate(conn, 0)
                with transaction(conn):
                    meta = {
                        "study_id": protocol.study_id,
                        "protocol_hash": protocol.hash,
                        "protocol_path": str(protocol.path),
                        "protocol_path_relative": display_path(protocol.path),
                        "created_at": now_iso(),
                        "created_by": _version(),
                    }
                    conn.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
                    conn.executemany(
                        "INSERT INTO protocol_files VALUES (?, ?, ?, ?, ?)",
                        [
                            (i, f.role, f.relpath, f.sha256, c)
                            for i, (f, c) in enumerate(zip(protocol.files, contents, strict=True))
                        ],
                    )
                    conn.execute(
                        "INSERT INTO events (code, at, kind, payload) VALUES (NULL, ?, 'study_created', ?)",
                        (now_iso(), to_json({"protocol": str(protocol.path), "hash": protocol.hash})),
                    )
            finally:
                conn.close()
            try:
                os.link(tmp, db_path)
            except FileExistsError:
                raise UserError(f"{display_path(db_path)} already exists: open it, or pass another --db PATH") from None
        except (StorageError, sqlite3.Error) as exc:  # named as the file the user asked for, not its build file
            raise built_as(db_path, tmp, exc) from None
        finally:
            for suffix in ("", "-wal", "-shm"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(f"{tmp}{suffix}")
        return cls.open(db_path)

    @classmethod
    def open(cls, db_path: Path | str, protocol_path: Path | str | None = None, verify: bool = True) -> StudyStore:
        """Open an existing study database.

        Refuses (UserError, one line) a missing file, a file that is not a vosa-study database, a damaged one,
        and one with a newer schema than this vosa-study supports. With ``verify`` (the default) the protocol
        file (``protocol_path``, else the path stored at init) is loaded and must match the stored hash: a
        change is refused once participants are enrolled, naming the file and the changed keys; before any
        enrollment the stored copy is updated to the new file. With ``verify=False`` (status, audit, export)
        nothing on disk but the database is read and ``protocol`` is the stored copy.
        """
        db_path = Path(db_path)
        conn = open_checked(db_path)
        try:
            stored = _stored_protocol(conn, db_path)
            store = cls(db_path, conn, stored)
            if verify:
                store.protocol = store._verified_protocol(protocol_path)
        except BaseException:
            conn.close()
            raise
        return store

    def _verified_protocol(self, protocol_path: Path | str | None) -> Protocol:
        if protocol_path is not None:
            path = Path(protocol_path)
        else:
            # The absolute path from init, else the same relative path from here (the study folder moved).
            path = self.protocol.path
            relative = self.meta().get("protocol_path_relative")
            if not path.is_file() and relative and Path(relative).is_file():
                path = Path(relative)
        if not path.is_file():
            # No --protocol here: run and enroll take none; the stored copy is what to restore from.
            raise UserError(
                f"the protocol file {display_path(path)} of {display_path(self.path)} is missing: restore it there "
                "(with its scenes; the database keeps a copy: `vosa-study export DIR` writes it to DIR/materials/)"
            )
        current = load_protocol(path)
        changes = self.protocol_changes(current)
        if not changes:
            return current
        if current.study_id != self.protocol.study_id or self._count_participants():
            n = self._count_participants()
            raise UserError(
                f"{'; '.join(changes)}; {display_path(self.path)} has {n} enrolled participant{'s' if n != 1 else ''} "
                "and its protocol is frozen: restore the file, or start a new study with a new study_id"
            )
        self._replace_protocol(current, changes)
        self.protocol_replaced = tuple(changes)
        return current

    def protocol_changes(self, current: Protocol) -> list[str]:
        """What differs between ``current`` and the stored protocol, one phrase per changed file (empty if same)."""
        stored = self._stored_files()
        if current.hash == self.protocol.hash:
            return []
        changes = []
        by_rel = {(f.role, f.relpath if f.role != "protocol" else ""): f for f in current.files}
        old_keys = set()
        for role, rel, sha, content in stored:
            key = (role, rel if role != "protocol" else "")
            old_keys.add(key)
            new = by_rel.get(key)
            shown = display_path(current.path) if role == "protocol" else display_path(current.path.parent / rel)
            if new is None:
                changes.append(f"the protocol no longer names {rel}")
            elif new.sha256 != sha:
                diff = ""
                if content is not None:
                    new_text = current.text if role == "protocol" else new.path.read_text("utf-8")
                    keys = diff_keys(content, new_text)
                    diff = f" ({', '.join(keys)})" if keys else " (formatting or comments)"
                changes.append(f"{shown} changed since the study was created{diff}")
        for key, f in by_rel.items():
            if key not in old_keys:
                changes.append(f"the protocol now also names {f.relpath}")
        return changes or ["the protocol changed since the study was created"]

    def _stored_files(self) -> list[tuple[str, str, str, str | None]]:
        return self.connection.execute(
            "SELECT role, relpath, sha256, content FROM protocol_files ORDER BY position"
        ).fetchall()

    def _replace_protocol(self, protocol: Protocol, changes: list[str]) -> None:
        old_hash = self.protocol.hash
        with transaction(self.connection) as c:
            c.execute("DELETE FROM protocol_files")
            for i, f in enumerate(protocol.files):
                content = None
                if f.role == "protocol":
                    content = protocol.text
                elif f.role == "scene":
                    content = f.text
                c.execute(
                    "INSERT INTO protocol_files VALUES (?, ?, ?, ?, ?)", (i, f.role, f.relpath, f.sha256, content)
                )
            c.execute("UPDATE meta SET value = ? WHERE key = 'protocol_hash'", (protocol.hash,))
            c.execute("UPDATE meta SET value = ? WHERE key = 'protocol_path'", (str(protocol.path),))
            c.execute("UPDATE meta SET value = ? WHERE key = 'protocol_path_relative'", (display_path(protocol.path),))
            c.execute(
                "INSERT INTO events (code, at, kind, payload) VALUES (NULL, ?, 'protocol_updated', ?)",
                (now_iso(),
                 to_json({"old_hash": old_hash, "new_hash": protocol.hash, "reason": "no participants yet",
                          "changes": changes})),
            )


    def close(self) -> None:
        """Close every open trajectory writer (committing their samples), then the connection."""
        try:
            for writer in list(self._writers.values()):
                writer.close()
        finally:
            self.connection.close()

    def __enter__(self) -> StudyStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def study_id(self) -> str:
        return self.protocol.study_id

    @property
    def schema_version(self) -> int:
        return int(self.connection.execute("PRAGMA user_version").fetchone()[0])

    def meta(self) -> dict[str, str]:
        """The study's metadata: study_id, protocol_hash, protocol_path (absolute), protocol_path_relative (to
        the working directory at init), created_at, created_by."""
        return dict(self.connection.execute("SELECT key, value FROM meta").fetchall())

    # -- progress ------------------------------------------------------------------------------------------

    def progress(self, code: str) -> Progress:
        """The participant's progress against ``Protocol.step_keys`` of their allocation."""
        code = self._canonical(code)
        keys = self.protocol.step_keys(self._allocation(code))
        done = self.completed_steps(code)
        counts = dict(
            self.connection.execute(
                "SELECT coalesce(outcome, 'open'), count(*) FROM attempts WHERE code = ? GROUP BY 1", (code,)
            ).fetchall()
        )
        running = self.running(code)
        # An attempt left open while nobody runs the participant was cut off (a kill, a power cut): counted
        # as interrupted now, before the next run marks it so.
        cut_off = counts.get("open", 0) if running is None else 0
        return Progress(
            code=code,
            steps_done=sum(1 for k in keys if k in done),
            steps_total=len(keys),
            current_step=next((k for k in keys if k not in done), None),
            attempts=sum(counts.values()),
            failures=counts.get("failure", 0),
            interrupted=counts.get("interrupted", 0) + cut_off,
            running=running,
        )


def _version() -> str:
    from study import __version__

    return f"vosa-study {__version__}"


def _stored_protocol(conn: sqlite3.Connection, db_path: Path) -> Protocol:
    """The protocol as stored at init, parsed from the stored text (no file on disk is read)."""
    try:
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        rows = conn.execute("SELECT role, relpath, sha256, content FROM protocol_files ORDER BY position").fetchall()
    except sqlite3.DatabaseError as exc:
        raise UserError(f"{display_path(db_path)} is damaged or not a vosa-study database (sqlite: {exc})") from None
    if not rows or rows[0][0] != "protocol" or "protocol_path" not in meta:
        raise UserError(f"{display_path(db_path)} holds no protocol: it was not made by `vosa-study init`")
    path = Path(meta["protocol_path"])
    files = tuple(
        ProtocolFile(role, rel, path if role == "protocol" else (path.parent / rel).resolve(), sha, text=content)
        for role, rel, sha, content in rows
    )
    return parse_protocol(rows[0][3], path, files=files)
