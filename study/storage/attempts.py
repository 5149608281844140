"""A session's steps and attempts: steps done, attempts begun and finished, their trajectories and intents."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from typing import Any

from study.storage.base import inserted_id
from study.storage.enrollment import Enrollment
from study.storage.gate import transaction
from study.storage.records import MEASURE_KEYS, OUTCOMES, PHASES, Attempt
from study.storage.trajectory import (
    INSERT_INTENTS,
    Intents,
    TrajectoryWriter,
    intents_row,
)
from study.storage.values import now_iso, plain, to_json


class AttemptRecords(Enrollment):
    """Steps recorded done, and every attempt with its outcome, measures, trajectory and intent sets."""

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
            return inserted_id(cur)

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
