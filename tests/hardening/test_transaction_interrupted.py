"""A Ctrl-C that lands just after ``BEGIN IMMEDIATE`` returned leaves no transaction open on the connection."""

from __future__ import annotations

import sqlite3

import pytest

from study.storage.gate import transaction


class _InterruptedAfterBegin(sqlite3.Connection):
    """A connection whose next BEGIN succeeds and is then met by a KeyboardInterrupt, as a signal would be."""

    interrupt_next_begin = False

    def execute(self, sql: str, *args: object) -> sqlite3.Cursor:  # type: ignore[override]
        cursor = super().execute(sql, *args)
        if sql.startswith("BEGIN") and self.interrupt_next_begin:
            self.interrupt_next_begin = False
            raise KeyboardInterrupt
        return cursor


def test_an_interrupt_right_after_begin_rolls_back_so_the_next_write_goes_through(tmp_path):
    conn = sqlite3.connect(tmp_path / "t.db", isolation_level=None, factory=_InterruptedAfterBegin)
    conn.execute("CREATE TABLE t (x INTEGER)")
    conn.interrupt_next_begin = True
    with pytest.raises(KeyboardInterrupt), transaction(conn):
        conn.execute("INSERT INTO t VALUES (1)")
    assert not conn.in_transaction
    with transaction(conn):  # the attempt kept as interrupted is written after the Ctrl-C
        conn.execute("INSERT INTO t VALUES (2)")
    assert conn.execute("SELECT x FROM t").fetchall() == [(2,)]
