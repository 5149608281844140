"""What every part of ``StudyStore`` holds: the database file, its connection, the study's protocol and the
open trajectory writers. The store's methods live by idea in the modules beside this one (``enrollment``,
``locks``, ``attempts``, ``answers``, ``events``, ``backup``); ``store.StudyStore`` composes them."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from study.protocol import Protocol
    from study.storage.trajectory import TrajectoryWriter


class StoreBase:
    """The state ``StudyStore.__init__`` sets, declared once for the parts that read it."""

    path: Path
    connection: sqlite3.Connection
    protocol: Protocol
    _writers: dict[int, TrajectoryWriter]


def inserted_id(cursor: sqlite3.Cursor) -> int:
    """The rowid of the row ``cursor``'s INSERT just wrote (sqlite3 leaves it None only when none was)."""
    if cursor.lastrowid is None:
        raise RuntimeError("the INSERT wrote no row")
    return cursor.lastrowid
