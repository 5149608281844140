"""The participant's confirmed answers: Likert answers and the preference after each task."""

from __future__ import annotations

from study.design import ROMAN
from study.storage.enrollment import Enrollment
from study.storage.gate import transaction
from study.storage.records import Answer, Preference
from study.storage.values import now_iso


class AnswerRecords(Enrollment):
    """Likert answers and preferences, each saved in its own transaction (saving again replaces it)."""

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
