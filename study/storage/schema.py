"""The study database's schema: the tables of each version and the migrations between them.

MIGRATIONS[v] brings a database from schema version v to v + 1 in one transaction; ``expected_columns`` is what
the gate compares a file against."""

from __future__ import annotations

import sqlite3

SCHEMA_VERSION = 1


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


def migrate(conn: sqlite3.Connection, version: int) -> None:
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


EXPECTED_COLUMNS = _expected_columns()
