"""``StudyStore``: the only writer of study data (see the package docstring for the API)."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import sqlite3
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from study.design import ROMAN, allocate
from study.errors import UserError, environment_error
from study.protocol import Protocol, ProtocolFile, diff_keys, load_protocol, parse_protocol, sha256_hex
from study.storage.gate import (
    StorageError,
    built_as,
    connect,
    open_checked,
    refusal,
    remove_stale_builds,
    transaction,
)
from study.storage.records import (
    DEMOGRAPHIC_KEYS,
    MEASURE_KEYS,
    OUTCOMES,
    PHASES,
    Answer,
    Attempt,
    Demographics,
    Event,
    Participant,
    Preference,
    Progress,
    validate_code,
    validate_demographics,
)
from study.storage.schema import (
    migrate,
)
from study.storage.trajectory import (
    INSERT_INTENTS,
    Intents,
    TrajectoryWriter,
    intents_row,
)
from study.storage.values import display_path, now_iso, plain, to_json

DATA_DIR = Path("data")


def default_db_path(study_id: str, data_dir: Path = DATA_DIR) -> Path:
    """Where a study's database lives by default: ``data/<study_id>.db`` (relative to the working directory)."""
    return Path(data_dir) / f"{study_id}.db"


def resolve_db_path(db: Path | str | None, data_dir: Path = DATA_DIR) -> Path:
    """The database a command uses: ``--db`` when given, else the only ``*.db`` under ``data/``.

    UserError when there is none (run ``vosa-study init``) or several (pass ``--db``).
    """
    if db is not None:
        return Path(db)
    candidates = sorted(Path(data_dir).glob("*.db"))
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise UserError(
            f"no study database under {data_dir}/: create one with `vosa-study init PROTOCOL`, or pass --db PATH"
        )
    names = ", ".join(str(c) for c in candidates)
    raise UserError(f"several study databases under {data_dir}/ ({names}): pass --db PATH to choose one")


BACKUP_TMP_SUFFIX = ".backup-tmp"


def _remove_stale_backups(dest: Path) -> None:
    """Delete what a killed ``backup`` to ``dest`` left beside it (``.NAME.PID.backup-tmp`` and its -journal,
    -wal, -shm), only where process PID is gone: a copy still being written by a live backup is kept."""
    from study.signals import process_alive

    prefix = f".{dest.name}."
    with contextlib.suppress(OSError):
        for entry in dest.parent.iterdir():
            name = entry.name
            if not name.startswith(prefix):
                continue
            rest = name[len(prefix):]
            pid, _, tail = rest.partition(".")
            if pid.isdigit() and ("." + tail).startswith(BACKUP_TMP_SUFFIX) and not process_alive(int(pid)):
                with contextlib.suppress(OSError):
                    entry.unlink()


class StudyStore:
    """One study's SQLite database. Create with ``create``, open with ``open``; close with ``close`` or ``with``.

    Attributes: ``path`` (the database file), ``protocol`` (the study's Protocol: the file on disk, checked
    against the stored copy, or the stored copy itself when opened with ``verify=False``), ``connection``
    (the main-thread sqlite3 connection; read-only use by export and analysis).
    """

    def __init__(self, path: Path, conn: sqlite3.Connection, protocol: Protocol) -> None:
        self.path = path
        self.connection = conn
        self.protocol = protocol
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
        self._replace_protocol(current)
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

    def _replace_protocol(self, protocol: Protocol) -> None:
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
                 to_json({"old_hash": old_hash, "new_hash": protocol.hash, "reason": "no participants yet"})),
            )

    def backup(self, dest: Path | str, pages_per_step: int = 256) -> Path:
        """A consistent copy of the study database at ``dest`` (a new file), safe while a session writes.

        SQLite's online backup API copies the database as one snapshot, including what is committed but still
        in the ``-wal`` file (a plain file copy of the ``.db`` alone misses it). The copy is written under a
        temporary name beside ``dest``, checked (``quick_check``), flushed to disk and renamed into place, so
        ``dest`` is the whole copy or absent. UserError when ``dest`` exists or cannot be written.
        """
        dest = Path(dest)
        shown = display_path(dest)
        if dest.exists() or dest.is_symlink():
            raise UserError(f"{shown} already exists: a backup never replaces a file; choose a new name")
        if not dest.parent.is_dir():
            raise UserError(f"{display_path(dest.parent)} is not an existing folder: create it first")
        _remove_stale_backups(dest)
        tmp = dest.with_name(f".{dest.name}.{os.getpid()}{BACKUP_TMP_SUFFIX}")
        try:
            copy = sqlite3.connect(str(tmp), isolation_level=None)
            try:
                # Pages are copied in steps; a writer committing between steps restarts the copy from a fresh
                # snapshot (SQLite's rule for a source written by another connection), so the result is consistent.
                self.connection.backup(copy, pages=pages_per_step)
                problems = [r[0] for r in copy.execute("PRAGMA quick_check(1)")]
                if problems != ["ok"]:
                    raise UserError(f"{shown}: the copy failed its check ({problems[0]}); nothing was kept")
                # One self-contained file: nothing of the copy may live in a -wal beside it.
                copy.execute("PRAGMA journal_mode = DELETE")
            finally:
                copy.close()
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            os.link(tmp, dest)  # refuses to replace a file that appeared meanwhile
        except FileExistsError:
            raise UserError(f"{shown} already exists: a backup never replaces a file; choose a new name") from None
        except sqlite3.Error as exc:
            raise refusal(shown, exc) from None
        finally:
            for suffix in ("", "-journal", "-wal", "-shm"):
                with contextlib.suppress(OSError):
                    os.unlink(f"{tmp}{suffix}")
        return dest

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

    # -- participants --------------------------------------------------------------------------------------

    def _count_participants(self) -> int:
        return int(self.connection.execute("SELECT count(*) FROM participants").fetchone()[0])

    def _canonical(self, code: str) -> str:
        validate_code(code)
        row = self.connection.execute("SELECT code FROM participants WHERE code = ?", (code,)).fetchone()
        if row is None:
            raise UserError(f"no participant {code} in {display_path(self.path)}: enroll them with "
                            f"`vosa-study enroll {code}`")
        return str(row[0])

    def _next_code(self) -> str:
        """The smallest free P<n>, zero-padded to at least two digits (P01, P02, ...)."""
        taken = {r[0].upper() for r in self.connection.execute("SELECT code FROM participants")}
        width = max(2, len(str(self.protocol.planned_n)))
        n = 1
        while f"P{n:0{width}d}" in taken:
            n += 1
        return f"P{n:0{width}d}"

    def enroll(
        self, code: str | None = None, demographics: Mapping[str, object] | None = None, simulated: bool = False
    ) -> Participant:
        """Enroll a participant and fix their allocation (the design's orders per task) in one transaction.

        ``code`` None gives the next free P01, P02, ... Refused (UserError): an invalid code, a code already
        enrolled (case-insensitively), invalid demographics (see ``validate_demographics``). Nothing is written
        when refused.
        """
        if code is not None:
            validate_code(code)
        demo = validate_demographics(demographics)
        p = self.protocol
        with transaction(self.connection) as c:
            index = c.execute("SELECT count(*) FROM participants").fetchone()[0]
            if code is None:
                code = self._next_code()
            else:
                row = c.execute("SELECT code, enrolled_at FROM participants WHERE code = ?", (code,)).fetchone()
                if row is not None:
                    raise UserError(f"participant {row[0]} is already enrolled in {display_path(self.path)} "
                                    f"(at {row[1]})")
            allocation = allocate(p.design, p.treatment_names, p.task_names, index)
            enrolled_at = now_iso()
            c.execute("INSERT INTO participants VALUES (?, ?, ?, ?)", (code, index, int(bool(simulated)), enrolled_at))
            c.executemany(
                "INSERT INTO allocations VALUES (?, ?, ?, ?)",
                [(code, task, pos, t) for task, order in allocation.items() for pos, t in enumerate(order)],
            )
            if demo is not None:
                c.execute(
                    "INSERT INTO demographics VALUES (?, ?, ?, ?, ?, ?)",
                    (code, demo.age, demo.gender, demo.handedness, demo.robot_experience, demo.game_experience),
                )
            c.execute(
                "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, 'enrolled', ?)",
                (code, enrolled_at, to_json({"index": index, "simulated": bool(simulated)})),
            )
        return Participant(code, index, bool(simulated), enrolled_at, allocation)

    def _allocation(self, code: str) -> dict[str, tuple[str, ...]]:
        rows = self.connection.execute(
            "SELECT task, treatment FROM allocations WHERE code = ? ORDER BY position", (code,)
        ).fetchall()
        out: dict[str, list[str]] = {task: [] for task in self.protocol.task_names}
        for task, treatment in rows:
            out.setdefault(task, []).append(treatment)
        return {task: tuple(order) for task, order in out.items()}

    def allocation(self, code: str) -> dict[str, tuple[str, ...]]:
        """{task: (treatment, ...)} in the participant's order, as fixed at enrollment."""
        return self._allocation(self._canonical(code))

    def participant(self, code: str) -> Participant:
        """The enrolled participant (UserError if unknown)."""
        code = self._canonical(code)
        row = self.connection.execute(
            "SELECT code, enrollment_index, simulated, enrolled_at FROM participants WHERE code = ?", (code,)
        ).fetchone()
        return Participant(row[0], row[1], bool(row[2]), row[3], self._allocation(code))

    def participants(self) -> list[Participant]:
        """Every participant, in enrollment order."""
        rows = self.connection.execute(
            "SELECT code, enrollment_index, simulated, enrolled_at FROM participants ORDER BY enrollment_index"
        ).fetchall()
        return [Participant(r[0], r[1], bool(r[2]), r[3], self._allocation(r[0])) for r in rows]

    def demographics(self, code: str) -> Demographics | None:
        """The participant's demographics, or None when none were given."""
        code = self._canonical(code)
        row = self.connection.execute(
            f"SELECT {', '.join(DEMOGRAPHIC_KEYS)} FROM demographics WHERE code = ?", (code,)
        ).fetchone()
        return None if row is None else Demographics(*row)

    # -- locking -------------------------------------------------------------------------------------------

    @contextlib.contextmanager
    def lock(self, code: str) -> Iterator[None]:
        """Hold the participant for this process: a second holder (any process, this one included) is refused.

        An exclusive ``flock`` on ``<db>.locks/<code>.lock`` is the guard: the kernel drops it when the holder
        dies, even on SIGKILL, so a stale lock never blocks a restart. The ``locks`` table records pid, host and
        start for the refusal message and ``status``; a row left by a dead holder is replaced.
        """
        code = self._canonical(code)
        lock_dir = self.path.with_name(self.path.name + ".locks")
        lock_dir.mkdir(exist_ok=True)
        handle = open(lock_dir / f"{code}.lock", "a+")  # noqa: SIM115 - held for the whole block
        try:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                row = self.connection.execute(
                    "SELECT pid, hostname, started_at FROM locks WHERE code = ?", (code,)
                ).fetchone()
                who = f"pid {row[0]} on {row[1]}, since {row[2]}" if row else "pid unknown"
                raise UserError(
                    f"{code} is being run by another process ({who}); wait for it to end or stop it"
                ) from None
            with transaction(self.connection) as c:
                stale = c.execute("SELECT pid, hostname, started_at FROM locks WHERE code = ?", (code,)).fetchone()
                c.execute(
                    "INSERT OR REPLACE INTO locks VALUES (?, ?, ?, ?)",
                    (code, os.getpid(), socket.gethostname(), now_iso()),
                )
                if stale is not None:
                    payload = {"pid": stale[0], "hostname": stale[1], "started_at": stale[2]}
                    c.execute(
                        "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, 'stale_lock_cleared', ?)",
                        (code, now_iso(), to_json(payload)),
                    )
            try:
                yield
            finally:
                with transaction(self.connection) as c:
                    c.execute("DELETE FROM locks WHERE code = ? AND pid = ?", (code, os.getpid()))
        finally:
            handle.close()  # closing the descriptor releases the flock

    def running(self, code: str) -> str | None:
        """Who holds the participant's lock now ("pid N on host since ..."), or None. A row whose holder died
        is not reported: the flock is probed."""
        code = self._canonical(code)
        row = self.connection.execute("SELECT pid, hostname, started_at FROM locks WHERE code = ?", (code,)).fetchone()
        if row is None:
            return None
        path = self.path.with_name(self.path.name + ".locks") / f"{code}.lock"
        try:
            with open(path, "a+") as handle:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return None
        except BlockingIOError:
            return f"pid {row[0]} on {row[1]} since {row[2]}"
        except OSError:
            return None

    # -- steps ---------------------------------------------------------------------------------------------

    def record_step_done(self, code: str, step_key: str, payload: Mapping[str, Any] | None = None) -> None:
        """Record that a session step is done (own transaction). Recording it again changes nothing."""
        code = self._canonical(code)
        if not isinstance(step_key, str) or not step_key:
            raise ValueError(f"step_key must be a non-empty string, got {step_key!r}")
        with transaction(self.connection) as c:
            c.execute(
                "INSERT OR IGNORE INTO steps VALUES (?, ?, ?, ?)",
                (code, step_key, now_iso(), None if payload is None else to_json(payload)),
            )

    def completed_steps(self, code: str) -> set[str]:
        """The step keys recorded done for the participant."""
        code = self._canonical(code)
        return {r[0] for r in self.connection.execute("SELECT step_key FROM steps WHERE code = ?", (code,))}

    # -- attempts ------------------------------------------------------------------------------------------

    def begin_attempt(
        self, code: str, task: str, treatment: str, phase: str = "task", started_at: float | None = None
    ) -> int:
        """Start an attempt (own transaction) and return its id; the attempt number (1, 2, ...) per
        (participant, task, treatment) is assigned here. ``task`` names a study task (phase "task") or a
        practice task (phase "practice"); ``started_at`` is Unix time in seconds (default: now)."""
        code = self._canonical(code)
        p = self.protocol
        if phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}, got {phase!r}")
        names = p.task_names if phase == "task" else tuple(t.name for t in p.practice)
        if task not in names:
            raise ValueError(f"unknown {phase} task {task!r}; the protocol has {names}")
        if treatment not in p.treatment_names:
            raise ValueError(f"unknown treatment {treatment!r}; the protocol has {p.treatment_names}")
        started = time.time() if started_at is None else float(started_at)
        with transaction(self.connection) as c:
            row = c.execute(
                "SELECT coalesce(max(attempt), 0) FROM attempts WHERE code = ? AND task = ? AND treatment = ?",
                (code, task, treatment),
            ).fetchone()
            cur = c.execute(
                "INSERT INTO attempts (code, block, task, treatment, attempt, started_at) VALUES (?, ?, ?, ?, ?, ?)",
                (code, phase, task, treatment, row[0] + 1, started),
            )
            return _inserted_id(cur)

    def finish_attempt(
        self, attempt_id: int, outcome: str, reason: str = "", measures: Mapping[str, Any] | None = None
    ) -> None:
        """Store an attempt's outcome and measures (own transaction), after committing its trajectory.

        outcome: success | failure | aborted | interrupted. measures: completion_time_s (s), input_magnitude
        (the authors' units: 10 x integral of ||u_h|| dt), input_integral_s (s), mode_switches, gripper_actions,
        ended_at (Unix s; default now); other keys are kept in ``extra``. ValueError for an unknown or already
        finished attempt. If the attempt's trajectory writer failed, the outcome is still stored, with
        ``extra["trajectory_error"]`` and a ``trajectory_write_failed`` event.
        """
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        writer = self._writers.get(attempt_id)
        m = dict(measures or {})
        if writer is not None:
            try:
                writer.close()
            except RuntimeError as exc:
                # The outcome and measures must not be lost with the trajectory: store them, note the gap.
                m["trajectory_error"] = str(exc)
        values = {k: plain(m.pop(k, None)) for k in MEASURE_KEYS}
        if values["ended_at"] is None:
            values["ended_at"] = time.time()
        with transaction(self.connection) as c:
            cur = c.execute(
                "UPDATE attempts SET outcome = ?, reason = ?, completion_time_s = ?, input_magnitude = ?, "
                "input_integral_s = ?, mode_switches = ?, gripper_actions = ?, ended_at = ?, extra = ? "
                "WHERE id = ? AND outcome IS NULL",
                (
                    outcome,
                    reason or None,
                    values["completion_time_s"],
                    values["input_magnitude"],
                    values["input_integral_s"],
                    values["mode_switches"],
                    values["gripper_actions"],
                    values["ended_at"],
                    to_json(m) if m else None,
                    attempt_id,
                ),
            )
            if cur.rowcount != 1:
                raise ValueError(f"attempt {attempt_id} does not exist or is already finished")
            if "trajectory_error" in m:
                c.execute(
                    "INSERT INTO events (code, at, kind, payload) SELECT code, ?, 'trajectory_write_failed', ? "
                    "FROM attempts WHERE id = ?",
                    (now_iso(), to_json({"attempt_id": attempt_id, "error": m["trajectory_error"]}), attempt_id),
                )

    def mark_interrupted_attempts(self, code: str) -> list[int]:
        """Mark the participant's attempts that began but never finished as "interrupted"; their ids.

        Call at resume, while holding the participant's lock (otherwise a running attempt would be marked).
        """
        code = self._canonical(code)
        with transaction(self.connection) as c:
            ids = [r[0] for r in c.execute("SELECT id FROM attempts WHERE code = ? AND outcome IS NULL", (code,))]
            for attempt_id in ids:
                last = c.execute("SELECT max(t) FROM trajectory WHERE attempt_id = ?", (attempt_id,)).fetchone()[0]
                c.execute(
                    "UPDATE attempts SET outcome = 'interrupted', reason = ?, extra = ? WHERE id = ?",
                    ("the session ended before the attempt finished", to_json({"last_sample_time_s": last}),
                     attempt_id),
                )
            if ids:
                c.execute(
                    "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, 'attempts_interrupted', ?)",
                    (code, now_iso(), to_json({"attempt_ids": ids})),
                )
        return ids

    def attempts(self, code: str | None = None) -> list[Attempt]:
        """Every attempt (of one participant when ``code`` is given), in the order they began."""
        sql = (
            "SELECT id, code, block, task, treatment, attempt, started_at, ended_at, outcome, reason, "
            "completion_time_s, input_magnitude, input_integral_s, mode_switches, gripper_actions, extra "
            "FROM attempts"
        )
        if code is None:
            rows = self.connection.execute(sql + " ORDER BY id").fetchall()
        else:
            rows = self.connection.execute(sql + " WHERE code = ? ORDER BY id", (self._canonical(code),)).fetchall()
        # r[:15] is the 15 columns before extra; mypy cannot count an untyped row's slice, so it fears a clash.
        return [Attempt(*r[:15], extra=json.loads(r[15]) if r[15] else {}) for r in rows]  # type: ignore[misc]

    def trajectory_writer(self, attempt_id: int, flush_interval_s: float = 0.5) -> TrajectoryWriter:
        """A writer for the attempt's samples (one at a time per attempt); close it, or ``finish_attempt`` does."""
        row = self.connection.execute("SELECT outcome FROM attempts WHERE id = ?", (attempt_id,)).fetchone()
        if row is None:
            raise ValueError(f"attempt {attempt_id} does not exist")
        if row[0] is not None:
            raise ValueError(f"attempt {attempt_id} is already finished ({row[0]})")
        if attempt_id in self._writers:
            raise ValueError(f"attempt {attempt_id} already has an open trajectory writer")
        writer = TrajectoryWriter(
            self.path, attempt_id, flush_interval_s=flush_interval_s, on_close=lambda w: self._writers.pop(w.attempt_id)
        )
        self._writers[attempt_id] = writer
        return writer

    def record_intents(self, attempt_id: int, time_s: float, intents: Intents) -> None:
        """Record the intent set in force from ``time_s`` (world clock, s): through the attempt's open
        trajectory writer (no disk wait), else in its own transaction. ``intents``: a vosa IntentSet, a
        sequence of Intents, or a sequence of (3,) positions in metres."""
        writer = self._writers.get(attempt_id)
        if writer is not None:
            writer.append_intents(time_s, intents)
            return
        with transaction(self.connection) as c:
            seq = c.execute("SELECT coalesce(max(seq) + 1, 0) FROM intents WHERE attempt_id = ?", (attempt_id,))
            c.execute(INSERT_INTENTS, intents_row(attempt_id, seq.fetchone()[0], time_s, intents))

    def trajectory(self, attempt_id: int) -> list[dict[str, Any]]:
        """The attempt's stored samples, in order, as dicts of the trajectory table's columns."""
        cur = self.connection.execute("SELECT * FROM trajectory WHERE attempt_id = ? ORDER BY seq", (attempt_id,))
        names = [d[0] for d in cur.description]
        return [dict(zip(names, row, strict=True)) for row in cur.fetchall()]

    # -- answers, preferences, events ----------------------------------------------------------------------

    def save_answer(self, code: str, task: str, treatment: str, item: str, value: int) -> None:
        """Store one confirmed Likert answer (own transaction); saving the same item again replaces it.

        ValueError for an unknown task, a treatment not in the participant's order, an unknown item, or a
        value that is not an integer on the questionnaire's scale.
        """
        code = self._canonical(code)
        q = self.protocol.questionnaire
        alloc = self._allocation(code)
        if task not in alloc:
            raise ValueError(f"unknown task {task!r}; the protocol has {tuple(alloc)}")
        if treatment not in alloc[task]:
            raise ValueError(f"treatment {treatment!r} is not in {code}'s order for {task}: {alloc[task]}")
        if item not in q.item_ids:
            raise ValueError(f"unknown questionnaire item {item!r}; the protocol has {q.item_ids}")
        if isinstance(value, bool) or not isinstance(value, int) or not q.scale_min <= value <= q.scale_max:
            raise ValueError(f"answer must be an integer {q.scale_min}-{q.scale_max}, got {value!r}")
        with transaction(self.connection) as c:
            c.execute(
                "INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (code, task, treatment, item) "
                "DO UPDATE SET value = excluded.value, answered_at = excluded.answered_at",
                (code, task, treatment, item, value, now_iso()),
            )

    def save_preference(self, code: str, task: str, preference: str, comment: str = "") -> None:
        """Store the task's preference (a blinded label of the protocol's options: "I", "II", ..., "none") and
        the optional comment (own transaction; saving again replaces it). The treatment the label stood for
        is resolved from the participant's allocation and stored beside it."""
        code = self._canonical(code)
        alloc = self._allocation(code)
        if task not in alloc:
            raise ValueError(f"unknown task {task!r}; the protocol has {tuple(alloc)}")
        options = self.protocol.preference.options
        if preference not in options:
            raise ValueError(f"preference must be one of {options}, got {preference!r}")
        if not isinstance(comment, str):
            raise ValueError(f"comment must be a string, got {comment!r}")
        treatment = None if preference == "none" else alloc[task][ROMAN.index(preference)]
        with transaction(self.connection) as c:
            c.execute(
                "INSERT INTO preferences VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (code, task) DO UPDATE SET "
                "preference = excluded.preference, treatment = excluded.treatment, comment = excluded.comment, "
                "answered_at = excluded.answered_at",
                (code, task, preference, treatment, comment, now_iso()),
            )

    def answers(self, code: str | None = None) -> list[Answer]:
        """Confirmed Likert answers (of one participant when ``code`` is given)."""
        sql = (
            "SELECT a.code, a.task, a.treatment, l.position, a.item, a.value, a.answered_at FROM answers a "
            "JOIN allocations l ON l.code = a.code AND l.task = a.task AND l.treatment = a.treatment"
        )
        if code is None:
            rows = self.connection.execute(sql + " ORDER BY a.code, a.task, l.position, a.item").fetchall()
        else:
            rows = self.connection.execute(
                sql + " WHERE a.code = ? ORDER BY a.task, l.position, a.item", (self._canonical(code),)
            ).fetchall()
        return [Answer(*r) for r in rows]

    def preferences(self, code: str | None = None) -> list[Preference]:
        """Preferences (of one participant when ``code`` is given)."""
        sql = "SELECT code, task, preference, treatment, comment, answered_at FROM preferences"
        if code is None:
            rows = self.connection.execute(sql + " ORDER BY code, task").fetchall()
        else:
            rows = self.connection.execute(sql + " WHERE code = ? ORDER BY task", (self._canonical(code),)).fetchall()
        return [Preference(*r) for r in rows]

    def log_event(self, code: str | None, kind: str, payload: Mapping[str, Any] | None = None) -> int:
        """Record an event (note, abort, session start / end, disconnect, ...) in its own transaction; its id.
        ``code`` None for a study-wide event."""
        if code is not None:
            code = self._canonical(code)
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"event kind must be a non-empty string, got {kind!r}")
        with transaction(self.connection) as c:
            cur = c.execute(
                "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, ?, ?)",
                (code, now_iso(), kind, to_json(payload or {})),
            )
            return _inserted_id(cur)

    def events(self, code: str | None = None) -> list[Event]:
        """Events in the order they happened (of one participant when ``code`` is given)."""
        sql = "SELECT id, code, at, kind, payload FROM events"
        if code is None:
            rows = self.connection.execute(sql + " ORDER BY id").fetchall()
        else:
            rows = self.connection.execute(sql + " WHERE code = ? ORDER BY id", (self._canonical(code),)).fetchall()
        return [Event(r[0], r[1], r[2], r[3], json.loads(r[4]) if r[4] else {}) for r in rows]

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


def _inserted_id(cursor: sqlite3.Cursor) -> int:
    """The rowid of the row ``cursor``'s INSERT just wrote (sqlite3 leaves it None only when none was)."""
    if cursor.lastrowid is None:
        raise RuntimeError("the INSERT wrote no row")
    return cursor.lastrowid
