"""Enrolling participants and reading them back: codes, allocations (fixed at enrollment), demographics."""

from __future__ import annotations

from collections.abc import Mapping

from study.design import allocate
from study.errors import UserError
from study.storage.base import StoreBase
from study.storage.gate import transaction
from study.storage.records import (
    DEMOGRAPHIC_KEYS,
    Demographics,
    Participant,
    validate_code,
    validate_demographics,
)
from study.storage.values import display_path, now_iso, to_json


class Enrollment(StoreBase):
    """The participants of the study; ``_canonical`` (a code as stored, UserError when unknown) is what every
    other part of the store matches a code with."""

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
