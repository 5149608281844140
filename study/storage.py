"""The study database (SPEC 3.6): one SQLite file per study, every confirmed thing committed when it happens.

``StudyStore`` is the only writer of study data. Durability: WAL journal, ``synchronous=FULL``, foreign keys on,
a busy timeout, and every event, answer, step and attempt outcome in its own transaction, so a crash, a Ctrl-C
or a power cut loses at most the trajectory samples of the last half second. Trajectory samples go through a
``TrajectoryWriter``: the control loop only enqueues; a background thread with its own connection commits
them in batches (at least every ``flush_interval_s``, 0.5 s, and at the attempt's end).

The session runner's API (all participant codes are matched case-insensitively)::

    store = StudyStore.create("data/vosapaper.db", load_protocol("protocols/paper.toml"))   # init
    store = StudyStore.open("data/vosapaper.db")          # refuses a protocol changed after enrollment
    p = store.enroll("P07", {"age": 25}, simulated=False) # or enroll(None) -> next free P01, P02, ...
    store.allocation("P07")                               # {"pick_and_place": ("sag", "teleop", "vosa"), ...}
    with store.lock("P07"):                               # no second process can run P07 meanwhile
        done = store.completed_steps("P07")               # {"practice/1", ...}; see Protocol.step_keys
        store.mark_interrupted_attempts("P07")            # attempts cut off by a crash -> "interrupted"
        a = store.begin_attempt("P07", "pick_and_place", "sag", phase="task", started_at=time.time())
        with store.trajectory_writer(a) as w:
            w.append({"time": 0.1, "ee_position": ee, "u_h": uh, "u_r": ur, "u": u, "alpha": 0.3,
                      "predicted_index": 1, "predicted_goal": g, "confidences": c, "phase": "grasping"})
            store.record_intents(a, 0.1, intent_set)      # when the intent set changes
        store.finish_attempt(a, "success", "", {"completion_time_s": 41.2, "input_magnitude": 180.3,
                             "input_integral_s": 18.03, "mode_switches": 4, "gripper_actions": 2,
                             "ended_at": time.time()})
        store.record_step_done("P07", "task/pick_and_place/sag/attempt")
        store.save_answer("P07", "pick_and_place", "sag", "trust", 6)
        store.save_preference("P07", "pick_and_place", "II", "comment")
        store.log_event("P07", "note", {"text": "participant asked for a break"})

Times: ``started_at`` / ``ended_at`` of attempts are Unix times in seconds (``time.time()``); trajectory and
intent ``time`` is seconds on the world's clock (``Observation.time``); other timestamps are ISO 8601 UTC
strings set by the store. Positions are metres in the robot's base frame.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import json
import math
import os
import queue
import re
import shutil
import socket
import sqlite3
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from study.design import ROMAN, allocate
from study.errors import UserError, environment_error
from study.protocol import Protocol, ProtocolFile, diff_keys, load_protocol, parse_protocol, sha256_hex
from study.signals import process_alive

SCHEMA_VERSION = 1
BUSY_TIMEOUT_MS = 10_000
DATA_DIR = Path("data")
OUTCOMES: tuple[str, ...] = ("success", "failure", "aborted", "interrupted")
PHASES: tuple[str, ...] = ("task", "practice")
MEASURE_KEYS: tuple[str, ...] = (
    "completion_time_s",
    "input_magnitude",
    "input_integral_s",
    "mode_switches",
    "gripper_actions",
    "ended_at",
)
DEMOGRAPHIC_KEYS: tuple[str, ...] = ("age", "gender", "handedness", "robot_experience", "game_experience")
HANDEDNESS: tuple[str, ...] = ("left", "right", "ambidextrous")
_CODE = re.compile(r"[A-Za-z0-9_-]{1,16}")
_SQLITE_MAGIC = b"SQLite format 3\x00"

_SCHEMA_V1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE protocol_files (
    position INTEGER PRIMARY KEY, role TEXT NOT NULL, relpath TEXT NOT NULL, sha256 TEXT NOT NULL, content TEXT
);
CREATE TABLE participants (
    code TEXT PRIMARY KEY COLLATE NOCASE,
    enrollment_index INTEGER NOT NULL UNIQUE,
    simulated INTEGER NOT NULL DEFAULT 0,
    enrolled_at TEXT NOT NULL
);
CREATE TABLE demographics (
    code TEXT PRIMARY KEY COLLATE NOCASE REFERENCES participants(code),
    age INTEGER, gender TEXT, handedness TEXT, robot_experience INTEGER, game_experience INTEGER
);
CREATE TABLE allocations (
    code TEXT NOT NULL COLLATE NOCASE REFERENCES participants(code),
    task TEXT NOT NULL, position INTEGER NOT NULL, treatment TEXT NOT NULL,
    PRIMARY KEY (code, task, position)
);
CREATE TABLE steps (
    code TEXT NOT NULL COLLATE NOCASE REFERENCES participants(code),
    step_key TEXT NOT NULL, done_at TEXT NOT NULL, payload TEXT,
    PRIMARY KEY (code, step_key)
);
CREATE TABLE attempts (
    id INTEGER PRIMARY KEY,
    code TEXT NOT NULL COLLATE NOCASE REFERENCES participants(code),
    block TEXT NOT NULL CHECK (block IN ('task', 'practice')),
    task TEXT NOT NULL, treatment TEXT NOT NULL, attempt INTEGER NOT NULL,
    started_at REAL NOT NULL, ended_at REAL,
    outcome TEXT CHECK (outcome IS NULL OR outcome IN ('success', 'failure', 'aborted', 'interrupted')),
    reason TEXT,
    completion_time_s REAL, input_magnitude REAL, input_integral_s REAL, mode_switches INTEGER,
    gripper_actions INTEGER, extra TEXT,
    UNIQUE (code, task, treatment, attempt)
);
CREATE TABLE trajectory (
    attempt_id INTEGER NOT NULL REFERENCES attempts(id), seq INTEGER NOT NULL, t REAL NOT NULL,
    ee_x REAL, ee_y REAL, ee_z REAL, uh_x REAL, uh_y REAL, uh_z REAL, ur_x REAL, ur_y REAL, ur_z REAL,
    u_x REAL, u_y REAL, u_z REAL, alpha REAL, predicted_index INTEGER, pred_x REAL, pred_y REAL, pred_z REAL,
    confidences TEXT, goals TEXT, phase TEXT, mode TEXT, gripper_closed INTEGER, homing INTEGER, extra TEXT,
    PRIMARY KEY (attempt_id, seq)
) WITHOUT ROWID;
CREATE TABLE intents (
    attempt_id INTEGER NOT NULL REFERENCES attempts(id), seq INTEGER NOT NULL, t REAL NOT NULL,
    frozen INTEGER NOT NULL DEFAULT 0, reason TEXT, count INTEGER, intents TEXT NOT NULL,
    PRIMARY KEY (attempt_id, seq)
);
CREATE TABLE answers (
    code TEXT NOT NULL COLLATE NOCASE REFERENCES participants(code),
    task TEXT NOT NULL, treatment TEXT NOT NULL, item TEXT NOT NULL, value INTEGER NOT NULL,
    answered_at TEXT NOT NULL,
    PRIMARY KEY (code, task, treatment, item)
);
CREATE TABLE preferences (
    code TEXT NOT NULL COLLATE NOCASE REFERENCES participants(code),
    task TEXT NOT NULL, preference TEXT NOT NULL, treatment TEXT, comment TEXT NOT NULL DEFAULT '',
    answered_at TEXT NOT NULL,
    PRIMARY KEY (code, task)
);
CREATE TABLE events (
    id INTEGER PRIMARY KEY, code TEXT COLLATE NOCASE, at TEXT NOT NULL, kind TEXT NOT NULL, payload TEXT
);
CREATE TABLE locks (
    code TEXT PRIMARY KEY COLLATE NOCASE, pid INTEGER NOT NULL, hostname TEXT NOT NULL, started_at TEXT NOT NULL
);
CREATE INDEX attempts_by_code ON attempts (code);
CREATE INDEX events_by_code ON events (code);
"""

# MIGRATIONS[v] brings a database from schema version v to v + 1; append, never edit, when the schema changes.
MIGRATIONS: tuple[str, ...] = (_SCHEMA_V1,)
assert len(MIGRATIONS) == SCHEMA_VERSION


class StorageError(UserError):
    """The study database cannot be read or written (damaged, disk full, read-only, busy): one line naming the
    file, the cause and what to do; what was confirmed before stays stored."""


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="microseconds")


def _show(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _connect(path: Path, check_same_thread: bool = True) -> sqlite3.Connection:
    """A connection in autocommit mode (transactions are explicit) with the durability pragmas set."""
    conn = sqlite3.connect(
        str(path), timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None, check_same_thread=check_same_thread
    )
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA synchronous = FULL")
    return conn


@contextlib.contextmanager
def _transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """BEGIN IMMEDIATE ... COMMIT: the write lock is taken up front, so a busy database waits, never deadlocks."""
    try:
        conn.execute("BEGIN IMMEDIATE")
    except sqlite3.Error as exc:
        raise _refusal(_db_name(conn), exc) from None
    try:
        yield conn
        conn.execute("COMMIT")
    except sqlite3.IntegrityError:
        with contextlib.suppress(sqlite3.Error):
            conn.execute("ROLLBACK")
        raise
    except sqlite3.Error as exc:
        # A full disk or a read-only file shows at the write or at COMMIT; the transaction is undone whole.
        with contextlib.suppress(sqlite3.Error):
            conn.execute("ROLLBACK")
        raise _refusal(_db_name(conn), exc) from None
    except BaseException:
        with contextlib.suppress(sqlite3.Error):
            conn.execute("ROLLBACK")
        raise


def _json(value: Any) -> str:
    return json.dumps(_plain(value), separators=(",", ":"), allow_nan=False)


def _plain(value: Any) -> Any:
    """Numpy scalars and arrays, tuples and paths -> JSON-ready Python values (NaN and inf -> None)."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "value") and isinstance(value.value, str):  # enums
        return value.value
    return str(value)


def validate_code(code: object) -> str:
    """A pseudonymous participant code: 1-16 of A-Z a-z 0-9 _ -, with at least one digit; UserError otherwise.

    The digit requirement refuses codes that are plainly names ("Alice"), which must never reach the data.
    """
    if not isinstance(code, str) or not _CODE.fullmatch(code) or not any(c.isdigit() for c in code):
        raise UserError(
            f"participant code {code!r}: expected 1-16 letters, digits, _ or -, with at least one digit "
            "(a pseudonymous code like P07, never a name)"
        )
    return code


@dataclass(frozen=True)
class Demographics:
    """Optional self-reported demographics, kept in their own table, never joined into trial data.

    age: years. gender: free text as given. handedness: left | right | ambidextrous. robot_experience and
    game_experience: self-rating 1 (none) to 7 (expert).
    """

    age: int | None = None
    gender: str | None = None
    handedness: str | None = None
    robot_experience: int | None = None
    game_experience: int | None = None

    def is_empty(self) -> bool:
        return all(getattr(self, k) is None for k in DEMOGRAPHIC_KEYS)


def _int_field(name: str, value: object, low: int, high: int, what: str) -> int:
    if isinstance(value, bool):
        value = None
    if isinstance(value, str) and re.fullmatch(r"[0-9]{1,4}", value.strip()):
        value = int(value.strip())
    if not isinstance(value, int) or not low <= value <= high:
        raise UserError(f"demographics {name} {value!r}: expected {what}, a whole number from {low} to {high}")
    return value


def validate_demographics(values: Mapping[str, object] | None) -> Demographics | None:
    """Check demographics given as {key: value} (values may be strings from the command line).

    Keys: age (years, 1-120), gender (text up to 40 printable characters, surrounding spaces removed),
    handedness (left / right / ambidextrous, any case), robot_experience and game_experience (1-7). None or an
    empty string means not given. Returns None when nothing is given; UserError names the bad key and value.
    """
    if values is None:
        return None
    if not isinstance(values, Mapping):
        raise UserError(f"demographics: expected a mapping of {', '.join(DEMOGRAPHIC_KEYS)}, got {values!r}")
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in DEMOGRAPHIC_KEYS:
            raise UserError(f"demographics: unknown key {key!r}; expected one of {', '.join(DEMOGRAPHIC_KEYS)}")
        if value is None or (isinstance(value, str) and not value.strip()):
            continue
        if key == "age":
            out[key] = _int_field(key, value, 1, 120, "the age in years")
        elif key in ("robot_experience", "game_experience"):
            out[key] = _int_field(key, value, 1, 7, "a self-rating (1 none, 7 expert)")
        elif key == "handedness":
            text = value.strip().lower() if isinstance(value, str) else None
            if text not in HANDEDNESS:
                raise UserError(f"demographics handedness {value!r}: expected one of {', '.join(HANDEDNESS)}")
            out[key] = text
        else:
            text = value.strip() if isinstance(value, str) else None
            if text is None or len(text) > 40 or not text.isprintable():
                raise UserError(f"demographics gender {value!r}: expected text of up to 40 printable characters")
            out[key] = text
    demo = Demographics(**out)
    return None if demo.is_empty() else demo


@dataclass(frozen=True)
class Participant:
    """An enrolled participant: pseudonymous code, 0-based enrollment index, simulated flag, enrollment time
    (ISO UTC) and the allocation fixed at enrollment ({task: treatment names in the participant's order})."""

    code: str
    index: int
    simulated: bool
    enrolled_at: str
    allocation: dict[str, tuple[str, ...]]


@dataclass(frozen=True)
class Attempt:
    """One attempt: ``phase`` "task" or "practice"; ``attempt`` counts from 1 per (participant, task,
    treatment); ``outcome`` None while running (or cut off, until ``mark_interrupted_attempts``). Times in
    Unix seconds; measures in the units of SPEC 3.4 (input_magnitude in the authors' units, 0.1 s at full
    deflection); ``extra`` holds any further measures the runner reported."""

    id: int
    participant: str
    phase: str
    task: str
    treatment: str
    attempt: int
    started_at: float
    ended_at: float | None
    outcome: str | None
    reason: str | None
    completion_time_s: float | None
    input_magnitude: float | None
    input_integral_s: float | None
    mode_switches: int | None
    gripper_actions: int | None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Answer:
    """One confirmed Likert answer; ``position`` is the treatment's 0-based place in the task's order."""

    participant: str
    task: str
    treatment: str
    position: int
    item: str
    value: int
    answered_at: str


@dataclass(frozen=True)
class Preference:
    """The preference after a task: the blinded label ("I", "II", ..., "none"), the treatment it stood for
    (None for "none"), and the optional comment."""

    participant: str
    task: str
    preference: str
    treatment: str | None
    comment: str
    answered_at: str


@dataclass(frozen=True)
class Event:
    id: int
    participant: str | None
    at: str
    kind: str
    payload: dict[str, Any]


@dataclass(frozen=True)
class Progress:
    """A participant's progress for ``status``: steps done / total, the first step not done (None when all are
    done), attempts and their outcomes, and who runs the participant now (None when nobody does)."""

    code: str
    steps_done: int
    steps_total: int
    current_step: str | None
    attempts: int
    failures: int
    interrupted: int
    running: str | None


class _Stop:
    pass


_STOP = _Stop()


def _vec3(value: Any) -> tuple[float | None, float | None, float | None]:
    if value is None:
        return (None, None, None)
    return (float(value[0]), float(value[1]), float(value[2]))


_SAMPLE_KEYS = frozenset((
    "time", "ee_position", "u_h", "u_r", "u", "alpha", "predicted_index", "predicted_goal", "confidences", "goals",
    "phase", "mode", "gripper_closed", "homing",
))


def _flag(value: Any) -> int | None:
    return None if value is None else int(bool(value))


def _sample_row(attempt_id: int, seq: int, s: Mapping[str, Any]) -> tuple[Any, ...]:
    extra = {k: v for k, v in s.items() if k not in _SAMPLE_KEYS}
    alpha = s.get("alpha")
    pred = s.get("predicted_index")
    conf = s.get("confidences")
    goals = s.get("goals")
    phase = s.get("phase")
    mode = s.get("mode")
    return (
        attempt_id,
        seq,
        float(s["time"]),
        *_vec3(s.get("ee_position")),
        *_vec3(s.get("u_h")),
        *_vec3(s.get("u_r")),
        *_vec3(s.get("u")),
        None if alpha is None else float(alpha),
        None if pred is None or pred < 0 else int(pred),
        *_vec3(s.get("predicted_goal")),
        None if conf is None else _json_floats(conf),
        None if goals is None else _json(goals),
        None if phase is None else str(_plain(phase)),
        None if mode is None else str(_plain(mode)),
        _flag(s.get("gripper_closed")),
        _flag(s.get("homing")),
        _json(extra) if extra else None,
    )


def _json_floats(values: Any) -> str:
    """A JSON array of floats, fast: the per-tick confidences are plain finite numbers (clipped to [0, 1])."""
    seq = values.tolist() if hasattr(values, "tolist") else list(values)
    if all(isinstance(v, float) and math.isfinite(v) for v in seq):
        return json.dumps(seq, separators=(",", ":"))
    return _json(seq)


def _intents_row(attempt_id: int, seq: int, t: float, intents: Any) -> tuple[Any, ...]:
    """An IntentSet (vosa.intents) or a sequence of Intents or of (3,) positions -> one intents row."""
    frozen, reason, count = False, None, None
    items = intents
    if hasattr(intents, "intents"):
        frozen, reason, count = bool(intents.frozen), intents.reason or None, intents.count
        items = intents.intents
    out = []
    for it in items:
        if hasattr(it, "position"):
            out.append({
                "position": _plain(it.position),
                "point_count": int(it.point_count),
                "extent": _plain(it.extent),
                "top_height": float(it.top_height),
            })
        else:
            out.append({"position": _plain(it)})
    return (attempt_id, seq, float(t), int(frozen), reason, count, _json(out))


_INSERT_SAMPLE = f"INSERT INTO trajectory VALUES ({', '.join('?' * 27)})"
_INSERT_INTENTS = "INSERT INTO intents VALUES (?, ?, ?, ?, ?, ?, ?)"


class TrajectoryWriter:
    """Writes one attempt's trajectory samples from a background thread with its own connection.

    ``append(sample)`` only puts the sample on a queue (a few microseconds), so the control loop never waits
    on the disk. The thread commits batches at least every ``flush_interval_s`` seconds, whenever
    ``batch_size`` samples are waiting, on ``flush()`` and on ``close()``. Sample keys (all but ``time``
    optional): time (s, world clock), ee_position (3,) m, u_h, u_r, u (3,) (u_h, u unitless stick / command
    directions; u_r the unit direction to the predicted goal), alpha, predicted_index (int; None or -1 for
    none), predicted_goal (3,) m, confidences (K,), goals (K, 3) m (the goals the confidences belong to),
    phase (str), mode ("xy" / "z"), gripper_closed, homing (bools); any other key is kept as JSON in ``extra``.
    Arrays are read by the thread later: pass values the caller will not modify (the policies' frozen
    diagnostics are). A write error is raised by the next ``append``, ``flush`` or ``close``.
    """

    def __init__(
        self,
        db_path: Path,
        attempt_id: int,
        flush_interval_s: float = 0.5,
        batch_size: int = 1000,
        on_close: Any = None,
    ) -> None:
        self.attempt_id = attempt_id
        self.flush_interval_s = flush_interval_s
        self.batch_size = batch_size
        self._db_path = db_path
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        # The thread sleeps on this between commits instead of blocking on the queue, so an append never
        # hands the GIL to a woken thread: the control loop pays for a queue put only.
        self._wake = threading.Event()
        self._error: BaseException | None = None
        self._closed = False
        self._on_close = on_close
        self.committed = 0
        self.batches = 0
        # Made here so a bad path fails in the caller; from then on only the writer thread uses it.
        conn = _connect(db_path, check_same_thread=False)
        try:
            # Continue numbering after samples already stored for this attempt (a writer reopened on it).
            row = conn.execute("SELECT max(seq) FROM trajectory WHERE attempt_id = ?", (attempt_id,)).fetchone()
            self._seq = 0 if row[0] is None else row[0] + 1
            row = conn.execute("SELECT max(seq) FROM intents WHERE attempt_id = ?", (attempt_id,)).fetchone()
            self._intent_seq = 0 if row[0] is None else row[0] + 1
        except BaseException:
            conn.close()
            raise
        self._thread = threading.Thread(target=self._run, args=(conn,), name=f"trajectory-{attempt_id}", daemon=True)
        self._thread.start()

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check(self) -> None:
        if self._error is not None:
            raise RuntimeError(
                f"trajectory writer for attempt {self.attempt_id} failed: {self._error}"
            ) from self._error
        if self._closed:
            raise RuntimeError(f"trajectory writer for attempt {self.attempt_id} is closed")

    def append(self, sample: Mapping[str, Any]) -> None:
        """Queue one sample (a mapping with at least ``time``); returns at once."""
        if self._error is not None or self._closed:
            self._check()
        if "time" not in sample:
            raise KeyError("a trajectory sample needs 'time' (seconds, world clock)")
        self._queue.put(("s", sample))
        if self._queue.qsize() >= self.batch_size:
            self._wake.set()

    def append_intents(self, time_s: float, intents: Any) -> None:
        """Queue the intent set (an IntentSet, Intents or positions) that holds from ``time_s`` on."""
        self._check()
        self._queue.put(("i", (time_s, intents)))

    def flush(self, timeout: float | None = 10.0) -> None:
        """Block until every sample appended so far is committed (or raise the writer's error)."""
        self._check()
        done = threading.Event()
        self._queue.put(done)
        self._wake.set()
        if not done.wait(timeout):
            raise TimeoutError(f"trajectory writer for attempt {self.attempt_id} did not flush in {timeout} s")
        if self._error is not None:
            self._check()

    def close(self) -> None:
        """Commit what is queued, stop the thread and close its connection. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._wake.set()
        self._thread.join()
        if self._on_close is not None:
            self._on_close(self)
        if self._error is not None:
            raise RuntimeError(
                f"trajectory writer for attempt {self.attempt_id} failed: {self._error}"
            ) from self._error

    def _run(self, conn: sqlite3.Connection) -> None:
        samples: list[tuple[Any, ...]] = []
        intents: list[tuple[Any, ...]] = []
        last = time.monotonic()

        def commit() -> None:
            nonlocal last
            last = time.monotonic()
            if not samples and not intents:
                return
            with _transaction(conn):
                conn.executemany(_INSERT_SAMPLE, samples)
                conn.executemany(_INSERT_INTENTS, intents)
            self.committed += len(samples)
            self.batches += 1
            samples.clear()
            intents.clear()

        waiting: list[threading.Event] = []
        try:
            while True:
                self._wake.wait(max(0.0, self.flush_interval_s - (time.monotonic() - last)))
                self._wake.clear()
                stop = False
                waiting.clear()
                while len(samples) < self.batch_size:
                    try:
                        item = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if item is _STOP:
                        stop = True
                    elif isinstance(item, threading.Event):
                        waiting.append(item)
                    elif item[0] == "s":
                        samples.append(_sample_row(self.attempt_id, self._seq, item[1]))
                        self._seq += 1
                    else:
                        intents.append(_intents_row(self.attempt_id, self._intent_seq, *item[1]))
                        self._intent_seq += 1
                full = len(samples) >= self.batch_size
                if full:
                    self._wake.set()  # more may be queued: drain on without sleeping
                if stop or waiting or full or time.monotonic() - last >= self.flush_interval_s:
                    commit()
                for event in waiting:
                    event.set()
                if stop:
                    return
        except BaseException as exc:
            self._error = exc
            # Release whoever waits on a flush; later items are dropped, the error is raised to the caller.
            for event in waiting:
                event.set()
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if isinstance(item, threading.Event):
                    item.set()
        finally:
            conn.close()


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
            raise UserError(f"{_show(db_path)} already exists: open it, or pass another --db PATH")
        try:
            db_path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise environment_error(exc, _show(db_path.parent)) from None
        _remove_stale_builds(db_path)
        tmp = db_path.with_name(f".{db_path.name}.{os.getpid()}.tmp")
        contents: list[str | None] = []
        for f in protocol.files:
            if f.role == "weights":
                contents.append(None)
                continue
            data = (f.text if f.text is not None else protocol.text).encode("utf-8")
            if sha256_hex(data) != f.sha256:
                raise UserError(f"{_show(f.path)} changed while the study was being created; run init again")
            contents.append(data.decode("utf-8"))
        try:
            conn = _connect(tmp)
            try:
                conn.execute("PRAGMA journal_mode = WAL")
                _migrate(conn, 0)
                with _transaction(conn):
                    meta = {
                        "study_id": protocol.study_id,
                        "protocol_hash": protocol.hash,
                        "protocol_path": str(protocol.path),
                        "protocol_path_relative": _show(protocol.path),
                        "created_at": _now(),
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
                        (_now(), _json({"protocol": str(protocol.path), "hash": protocol.hash})),
                    )
            finally:
                conn.close()
            try:
                os.link(tmp, db_path)
            except FileExistsError:
                raise UserError(f"{_show(db_path)} already exists: open it, or pass another --db PATH") from None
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
        conn = _open_checked(db_path)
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
            raise UserError(
                f"the protocol file {_show(path)} of {_show(self.path)} is missing: restore it, or pass --protocol PATH"
            )
        current = load_protocol(path)
        changes = self.protocol_changes(current)
        if not changes:
            return current
        if current.study_id != self.protocol.study_id or self._count_participants():
            n = self._count_participants()
            raise UserError(
                f"{'; '.join(changes)}; {_show(self.path)} has {n} enrolled participant{'s' if n != 1 else ''} "
                "and its protocol is frozen: restore the file, or start a new study with a new study_id"
            )
        self._replace_protocol(current)
        return current

    def check_protocol(self, path: Path | str | None = None) -> Protocol:
        """Load the protocol file (default: the stored path) and refuse it (UserError) if it differs from the
        study's stored protocol at all; returns it when identical."""
        current = load_protocol(Path(path) if path is not None else self.protocol.path)
        changes = self.protocol_changes(current)
        if changes:
            raise UserError(
                f"{'; '.join(changes)}; the study {self.protocol.study_id} was created with another protocol"
            )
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
            shown = _show(current.path) if role == "protocol" else _show(current.path.parent / rel)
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
        with _transaction(self.connection) as c:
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
            c.execute("UPDATE meta SET value = ? WHERE key = 'protocol_path_relative'", (_show(protocol.path),))
            c.execute(
                "INSERT INTO events (code, at, kind, payload) VALUES (NULL, ?, 'protocol_updated', ?)",
                (_now(), _json({"old_hash": old_hash, "new_hash": protocol.hash, "reason": "no participants yet"})),
            )

    def backup(self, dest: Path | str, pages_per_step: int = 256) -> Path:
        """A consistent copy of the study database at ``dest`` (a new file), safe while a session writes.

        SQLite's online backup API copies the database as one snapshot, including what is committed but still
        in the ``-wal`` file (a plain file copy of the ``.db`` alone misses it). The copy is written under a
        temporary name beside ``dest``, checked (``quick_check``), flushed to disk and renamed into place, so
        ``dest`` is the whole copy or absent. UserError when ``dest`` exists or cannot be written.
        """
        dest = Path(dest)
        shown = _show(dest)
        if dest.exists() or dest.is_symlink():
            raise UserError(f"{shown} already exists: a backup never replaces a file; choose a new name")
        if not dest.parent.is_dir():
            raise UserError(f"{_show(dest.parent)} is not an existing folder: create it first")
        tmp = dest.with_name(f".{dest.name}.{os.getpid()}.backup-tmp")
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
            raise _refusal(shown, exc) from None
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
        return self.connection.execute("PRAGMA user_version").fetchone()[0]

    def meta(self) -> dict[str, str]:
        """The study's metadata: study_id, protocol_hash, protocol_path (absolute), protocol_path_relative (to
        the working directory at init), created_at, created_by."""
        return dict(self.connection.execute("SELECT key, value FROM meta").fetchall())

    # -- participants --------------------------------------------------------------------------------------

    def _count_participants(self) -> int:
        return self.connection.execute("SELECT count(*) FROM participants").fetchone()[0]

    def _canonical(self, code: str) -> str:
        validate_code(code)
        row = self.connection.execute("SELECT code FROM participants WHERE code = ?", (code,)).fetchone()
        if row is None:
            raise UserError(f"no participant {code} in {_show(self.path)}: enroll them with `vosa-study enroll {code}`")
        return row[0]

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
        with _transaction(self.connection) as c:
            index = c.execute("SELECT count(*) FROM participants").fetchone()[0]
            if code is None:
                code = self._next_code()
            else:
                row = c.execute("SELECT code, enrolled_at FROM participants WHERE code = ?", (code,)).fetchone()
                if row is not None:
                    raise UserError(f"participant {row[0]} is already enrolled in {_show(self.path)} (at {row[1]})")
            allocation = allocate(p.design, p.treatment_names, p.task_names, index)
            enrolled_at = _now()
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
                (code, enrolled_at, _json({"index": index, "simulated": bool(simulated)})),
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
            with _transaction(self.connection) as c:
                stale = c.execute("SELECT pid, hostname, started_at FROM locks WHERE code = ?", (code,)).fetchone()
                c.execute(
                    "INSERT OR REPLACE INTO locks VALUES (?, ?, ?, ?)",
                    (code, os.getpid(), socket.gethostname(), _now()),
                )
                if stale is not None:
                    payload = {"pid": stale[0], "hostname": stale[1], "started_at": stale[2]}
                    c.execute(
                        "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, 'stale_lock_cleared', ?)",
                        (code, _now(), _json(payload)),
                    )
            try:
                yield
            finally:
                with _transaction(self.connection) as c:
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
        with _transaction(self.connection) as c:
            c.execute(
                "INSERT OR IGNORE INTO steps VALUES (?, ?, ?, ?)",
                (code, step_key, _now(), None if payload is None else _json(payload)),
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
        with _transaction(self.connection) as c:
            row = c.execute(
                "SELECT coalesce(max(attempt), 0) FROM attempts WHERE code = ? AND task = ? AND treatment = ?",
                (code, task, treatment),
            ).fetchone()
            cur = c.execute(
                "INSERT INTO attempts (code, block, task, treatment, attempt, started_at) VALUES (?, ?, ?, ?, ?, ?)",
                (code, phase, task, treatment, row[0] + 1, started),
            )
            return int(cur.lastrowid)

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
        values = {k: _plain(m.pop(k, None)) for k in MEASURE_KEYS}
        if values["ended_at"] is None:
            values["ended_at"] = time.time()
        with _transaction(self.connection) as c:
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
                    _json(m) if m else None,
                    attempt_id,
                ),
            )
            if cur.rowcount != 1:
                raise ValueError(f"attempt {attempt_id} does not exist or is already finished")
            if "trajectory_error" in m:
                c.execute(
                    "INSERT INTO events (code, at, kind, payload) SELECT code, ?, 'trajectory_write_failed', ? "
                    "FROM attempts WHERE id = ?",
                    (_now(), _json({"attempt_id": attempt_id, "error": m["trajectory_error"]}), attempt_id),
                )

    def mark_interrupted_attempts(self, code: str) -> list[int]:
        """Mark the participant's attempts that began but never finished as "interrupted"; their ids.

        Call at resume, while holding the participant's lock (otherwise a running attempt would be marked).
        """
        code = self._canonical(code)
        with _transaction(self.connection) as c:
            ids = [r[0] for r in c.execute("SELECT id FROM attempts WHERE code = ? AND outcome IS NULL", (code,))]
            for attempt_id in ids:
                last = c.execute("SELECT max(t) FROM trajectory WHERE attempt_id = ?", (attempt_id,)).fetchone()[0]
                c.execute(
                    "UPDATE attempts SET outcome = 'interrupted', reason = ?, extra = ? WHERE id = ?",
                    ("the session ended before the attempt finished", _json({"last_sample_time_s": last}), attempt_id),
                )
            if ids:
                c.execute(
                    "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, 'attempts_interrupted', ?)",
                    (code, _now(), _json({"attempt_ids": ids})),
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
        return [Attempt(*r[:15], extra=json.loads(r[15]) if r[15] else {}) for r in rows]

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

    def record_intents(self, attempt_id: int, time_s: float, intents: Any) -> None:
        """Record the intent set in force from ``time_s`` (world clock, s): through the attempt's open
        trajectory writer (no disk wait), else in its own transaction. ``intents``: a vosa IntentSet, a
        sequence of Intents, or a sequence of (3,) positions in metres."""
        writer = self._writers.get(attempt_id)
        if writer is not None:
            writer.append_intents(time_s, intents)
            return
        with _transaction(self.connection) as c:
            seq = c.execute("SELECT coalesce(max(seq) + 1, 0) FROM intents WHERE attempt_id = ?", (attempt_id,))
            c.execute(_INSERT_INTENTS, _intents_row(attempt_id, seq.fetchone()[0], time_s, intents))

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
        with _transaction(self.connection) as c:
            c.execute(
                "INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (code, task, treatment, item) "
                "DO UPDATE SET value = excluded.value, answered_at = excluded.answered_at",
                (code, task, treatment, item, value, _now()),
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
        with _transaction(self.connection) as c:
            c.execute(
                "INSERT INTO preferences VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (code, task) DO UPDATE SET "
                "preference = excluded.preference, treatment = excluded.treatment, comment = excluded.comment, "
                "answered_at = excluded.answered_at",
                (code, task, preference, treatment, comment, _now()),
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
        with _transaction(self.connection) as c:
            cur = c.execute(
                "INSERT INTO events (code, at, kind, payload) VALUES (?, ?, ?, ?)",
                (code, _now(), kind, _json(payload or {})),
            )
            return int(cur.lastrowid)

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


def _migrate(conn: sqlite3.Connection, version: int) -> None:
    """Apply MIGRATIONS[version:], each with its user_version bump in one transaction."""
    for v in range(version, SCHEMA_VERSION):
        conn.execute("BEGIN IMMEDIATE")
        try:
            for statement in _statements(MIGRATIONS[v]):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {v + 1}")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")


def _statements(script: str) -> list[str]:
    # The schema scripts hold no semicolons inside statements, so a split is exact; executescript would
    # commit on its own and break the one-transaction-per-migration rule.
    return [s.strip() for s in script.split(";") if s.strip()]


# Every table of the current schema with its columns: a file lacking one is damaged or not ours.
def _expected_columns() -> dict[str, tuple[str, ...]]:
    conn = sqlite3.connect(":memory:")
    try:
        for script in MIGRATIONS:
            for statement in _statements(script):
                conn.execute(statement)
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        return {t: tuple(r[1] for r in conn.execute(f"PRAGMA table_info({t})")) for t in tables}
    finally:
        conn.close()


_RESTORE = "restore the latest backup (made with `vosa-study backup DEST`) and keep this file for inspection"


def _refusal(shown: str, exc: sqlite3.Error) -> StorageError:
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


def _nearly_full(shown: str) -> bool:
    try:
        return shutil.disk_usage(Path(shown).parent).free < 1_000_000
    except (OSError, ValueError):
        return False


def _db_name(conn: sqlite3.Connection) -> str:
    """The connection's main database file, as shown to the user (for error lines)."""
    try:
        row = conn.execute("PRAGMA database_list").fetchone()
        return _show(Path(row[2])) if row and row[2] else "the study database"
    except sqlite3.Error:
        return "the study database"


def _open_checked(db_path: Path) -> sqlite3.Connection:
    """The one gate every command opens a study database through.

    Checks, before anything is written: the file exists and is readable, starts with SQLite's header, passes
    SQLite's ``quick_check`` (page structure, cheap), has a schema version this vosa-study supports, and holds
    every table and column of our schema plus the study's metadata. Anything else is refused with one line
    (UserError) naming the file, the cause and what to do.
    """
    shown = _show(db_path)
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
        conn = _connect(db_path)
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
            _migrate(conn, version)
        for table, columns in _EXPECTED_COLUMNS.items():
            have = tuple(r[1] for r in conn.execute(f"PRAGMA table_info({table})"))
            if have != columns:
                what = "is missing" if not have else "has other columns than expected"
                raise UserError(f"{shown} is damaged: its table {table} {what}; nothing was written: {_RESTORE}")
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        missing = [k for k in ("study_id", "protocol_hash", "protocol_path") if not meta.get(k)]
        if missing:
            raise UserError(f"{shown} is damaged: its metadata lack {', '.join(missing)}; nothing was written: "
                            f"{_RESTORE}")
    except BaseException as exc:
        if conn is not None:
            conn.close()
        _remove_unused(made)
        if isinstance(exc, sqlite3.Error):
            raise _refusal(shown, exc) from None
        raise
    return conn


def _remove_stale_builds(db_path: Path) -> None:
    """Delete what a killed ``init`` left beside ``db_path``: its half-built ``.<name>.<pid>.tmp`` file (and its
    -wal / -shm) when process <pid> is gone. Never the database itself: only that exact temporary name."""
    pattern = re.compile(rf"\.{re.escape(db_path.name)}\.(\d+)\.tmp(-wal|-shm|-journal)?")
    with contextlib.suppress(OSError):
        for entry in db_path.parent.iterdir():
            match = pattern.fullmatch(entry.name)
            if match and int(match.group(1)) != os.getpid() and not process_alive(int(match.group(1))):
                with contextlib.suppress(OSError):
                    entry.unlink()


def _remove_unused(companions: list[Path]) -> None:
    """Delete the -wal / -shm files that opening a refused database created: they hold nothing (a -wal of
    zero bytes), so a refusal leaves the folder as it was."""
    wal = [p for p in companions if p.name.endswith("-wal")]
    if any(p.exists() and p.stat().st_size > 0 for p in wal):
        return
    for p in companions:
        with contextlib.suppress(OSError):
            p.unlink()


_EXPECTED_COLUMNS = _expected_columns()


def _stored_protocol(conn: sqlite3.Connection, db_path: Path) -> Protocol:
    """The protocol as stored at init, parsed from the stored text (no file on disk is read)."""
    try:
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        rows = conn.execute("SELECT role, relpath, sha256, content FROM protocol_files ORDER BY position").fetchall()
    except sqlite3.DatabaseError as exc:
        raise UserError(f"{_show(db_path)} is damaged or not a vosa-study database (sqlite: {exc})") from None
    if not rows or rows[0][0] != "protocol" or "protocol_path" not in meta:
        raise UserError(f"{_show(db_path)} holds no protocol: it was not made by `vosa-study init`")
    path = Path(meta["protocol_path"])
    files = tuple(
        ProtocolFile(role, rel, path if role == "protocol" else (path.parent / rel).resolve(), sha, text=content)
        for role, rel, sha, content in rows
    )
    return parse_protocol(rows[0][3], path, files=files)


def study_summary(store: StudyStore) -> Sequence[Progress]:
    """Every participant's progress, in enrollment order (what ``vosa-study status`` shows)."""
    return [store.progress(p.code) for p in store.participants()]
