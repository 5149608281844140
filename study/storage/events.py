"""The study's event log: notes, aborts, session starts and ends, disconnects, ..."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from study.storage.base import inserted_id
from study.storage.enrollment import Enrollment
from study.storage.gate import transaction
from study.storage.records import Event
from study.storage.values import now_iso, to_json


class EventLog(Enrollment):
    """Events in the order they happened, each committed in its own transaction."""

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
            return inserted_id(cur)

    def events(self, code: str | None = None) -> list[Event]:
        """Events in the order they happened (of one participant when ``code`` is given)."""
        sql = "SELECT id, code, at, kind, payload FROM events"
        if code is None:
            rows = self.connection.execute(sql + " ORDER BY id").fetchall()
        else:
            rows = self.connection.execute(sql + " WHERE code = ? ORDER BY id", (self._canonical(code),)).fetchall()
        return [Event(r[0], r[1], r[2], r[3], json.loads(r[4]) if r[4] else {}) for r in rows]
