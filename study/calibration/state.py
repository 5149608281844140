"""A calibration run's record on disk, ``DIR/calibration.db`` (SQLite): what makes a killed run resumable.

Tables: ``meta`` (the calibration's fingerprint and file, the wall seconds of its runs so far, and the fit the
check pilots were made at: ``checks_made_for``),
``simulations`` (round, index, pilot seed, the parameters drawn, and the statistics once the simulation finished:
NULL until then) and ``checks`` (the check pilots at the fitted parameters: index, seed, statistics). A round's
parameters are stored, all at once, before any of its simulations starts, and each result as it arrives (one
transaction each): a run killed at any moment loses at most the simulations in flight, and run again it draws
nothing anew, only runs what has no result. The runner adds its wall seconds to ``meta``'s ``wall_s`` with each
result it stores and at its report, so a killed run's time counts up to its last stored result.

A folder is a run's only when its database's fingerprint is the calibration's (``study.calibration.spec``): a
different calibration into the same folder, or a folder holding other files, is refused.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from study.errors import UserError

STATE_FILE = "calibration.db"
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS simulations (
    round INTEGER NOT NULL, idx INTEGER NOT NULL, seed INTEGER NOT NULL, theta TEXT NOT NULL, stats TEXT,
    PRIMARY KEY (round, idx));
CREATE TABLE IF NOT EXISTS checks (idx INTEGER PRIMARY KEY, seed INTEGER NOT NULL, stats TEXT NOT NULL);
"""


def _dump(values: Sequence[float]) -> str:
    # JSON has no NaN: a statistic the data could not give is stored as null.
    return json.dumps([None if not math.isfinite(float(v)) else float(v) for v in values])


def _load(text: str) -> list[float]:
    return [math.nan if v is None else float(v) for v in json.loads(text)]


class CalibrationState:
    """The run's database in ``folder``; opened (and created) by ``open``."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self.conn, self.path = conn, path

    @classmethod
    def open(cls, folder: Path, fingerprint: str, source: str, earlier: Sequence[str] = (),
             refused: Mapping[str, str] | None = None) -> CalibrationState:
        """Open or create the run's state in ``folder`` for the calibration with ``fingerprint`` (from the file
        ``source``); a folder stored under one of the ``earlier`` fingerprints of the same calibration (an
        earlier version of the code's) is taken and given ``fingerprint``. UserError for a folder holding another
        calibration or files that are not a run's, and for one under a ``refused`` fingerprint (this calibration,
        its results not this code's: the message says why)."""
        if folder.exists() and not folder.is_dir():
            raise UserError(f"--out {folder}: exists and is not a folder; expected a folder for the calibration")
        path = folder / STATE_FILE
        if folder.is_dir() and not path.is_file() and any(folder.iterdir()):
            raise UserError(f"--out {folder}: holds files but no {STATE_FILE}; expected a new or empty folder, or "
                            "the folder of this calibration's earlier run")
        folder.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(path, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        conn.executescript(SCHEMA)
        row = conn.execute("SELECT value FROM meta WHERE key = 'fingerprint'").fetchone()
        if row is None:
            with conn:
                conn.execute("INSERT INTO meta VALUES ('fingerprint', ?), ('file', ?)", (fingerprint, source))
        elif row[0] in earlier:
            with conn:
                conn.execute("UPDATE meta SET value = ? WHERE key = 'fingerprint'", (fingerprint,))
                # Its check pilots were made at the fit of all the rounds it had: a run never checks before then.
                made = conn.execute("SELECT 1 FROM meta WHERE key = 'checks_made_for'").fetchone()
                rounds = conn.execute("SELECT max(round) FROM simulations").fetchone()[0]
                if made is None and rounds is not None and conn.execute("SELECT 1 FROM checks").fetchone():
                    conn.execute("INSERT INTO meta VALUES ('checks_made_for', ?)",
                                 (json.dumps({"rounds": int(rounds) + 1, "fitted": None}),))
        elif refused and row[0] in refused:
            conn.close()
            raise UserError(f"--out {folder}: holds a run of {source} whose results this code would not give: "
                            f"{refused[row[0]]}")
        elif row[0] != fingerprint:
            before = conn.execute("SELECT value FROM meta WHERE key = 'file'").fetchone()
            conn.close()
            raise UserError(f"--out {folder}: holds a run of another calibration ({before[0] if before else '?'}, "
                            f"or this file before it was changed); use a new folder for {source}")
        return cls(conn, path)

    def close(self) -> None:
        self.conn.close()

    def round_drawn(self, round_index: int) -> bool:
        """The round's parameters are stored."""
        return self.conn.execute("SELECT 1 FROM simulations WHERE round = ? LIMIT 1", (round_index,)).fetchone() \
            is not None

    def store_round(self, round_index: int, theta: np.ndarray, seeds: Sequence[int]) -> None:
        """Store a round's parameter rows and pilot seeds (one transaction)."""
        with self.conn:
            self.conn.executemany("INSERT INTO simulations (round, idx, seed, theta) VALUES (?, ?, ?, ?)",
                                  [(round_index, i, int(s), _dump(row)) for i, (row, s) in
                                   enumerate(zip(theta, seeds, strict=True))])

    def pending(self, round_index: int) -> list[tuple[int, int, list[float]]]:
        """(index, seed, parameters) of the round's simulations without a result."""
        rows = self.conn.execute("SELECT idx, seed, theta FROM simulations WHERE round = ? AND stats IS NULL "
                                 "ORDER BY idx", (round_index,)).fetchall()
        return [(int(i), int(s), _load(t)) for i, s, t in rows]

    def store_result(self, round_index: int, index: int, stats: Sequence[float]) -> None:
        with self.conn:
            self.conn.execute("UPDATE simulations SET stats = ? WHERE round = ? AND idx = ?",
                              (_dump(stats), round_index, index))

    def finished(self, up_to_round: int) -> tuple[np.ndarray, np.ndarray]:
        """(theta, statistics) of every finished simulation of rounds 0 .. up_to_round, in (round, index) order."""
        rows = self.conn.execute("SELECT theta, stats FROM simulations WHERE round <= ? AND stats IS NOT NULL "
                                 "ORDER BY round, idx", (up_to_round,)).fetchall()
        if not rows:
            return np.empty((0, 0)), np.empty((0, 0))
        return np.array([_load(t) for t, _ in rows]), np.array([_load(s) for _, s in rows])

    def count(self, rounds: int | None = None) -> tuple[int, int]:
        """(simulations with a result, simulations drawn), of the first ``rounds`` rounds (default: all stored;
        a run given fewer rounds than it has keeps the later ones, unused)."""
        below = 2**62 if rounds is None else rounds
        done, drawn = self.conn.execute("SELECT count(stats), count(*) FROM simulations WHERE round < ?",
                                        (below,)).fetchone()
        return int(done), int(drawn)

    def add_wall_s(self, seconds: float) -> float:
        """Add wall ``seconds`` to the calibration's total (meta ``wall_s``) and return the total: what the
        calibration took over all its runs (the runner adds a run's time with each result it stores, so a killed
        run's counts up to its last stored result)."""
        row = self.conn.execute("SELECT value FROM meta WHERE key = 'wall_s'").fetchone()
        total = (float(row[0]) if row is not None else 0.0) + float(seconds)
        with self.conn:
            self.conn.execute("INSERT OR REPLACE INTO meta VALUES ('wall_s', ?)", (repr(total),))
        return total

    def checks_made_for(self) -> dict[str, Any] | None:
        """The fit the stored check pilots were made at: {"rounds": the rounds the posterior had, "fitted": the
        fitted parameter values, or None for checks stored before this was kept}; None before any check."""
        row = self.conn.execute("SELECT value FROM meta WHERE key = 'checks_made_for'").fetchone()
        return None if row is None else dict(json.loads(row[0]))

    def start_checks(self, rounds: int, fitted: dict[str, float]) -> bool:
        """Make the stored check pilots those of the fit of ``rounds`` rounds at ``fitted``; whether they start
        afresh: checks stored at another fit (the run was given more rounds, or fewer), or of a fit not known
        (none recorded), are deleted, and then any check pilot's folder left over is the caller's to remove.
        One transaction."""
        made = self.checks_made_for()
        same = made is not None and made["rounds"] == rounds and made["fitted"] in (None, fitted)
        with self.conn:
            if not same:
                self.conn.execute("DELETE FROM checks")
            self.conn.execute("INSERT OR REPLACE INTO meta VALUES ('checks_made_for', ?)",
                              (json.dumps({"rounds": rounds, "fitted": fitted}),))
        return not same

    def checks(self) -> dict[int, list[float]]:
        """{check index: statistics} of the check pilots done."""
        return {int(i): _load(s) for i, s in self.conn.execute("SELECT idx, stats FROM checks ORDER BY idx")}

    def store_check(self, index: int, seed: int, stats: Sequence[float]) -> None:
        with self.conn:
            self.conn.execute("INSERT OR REPLACE INTO checks VALUES (?, ?, ?)", (index, seed, _dump(stats)))
