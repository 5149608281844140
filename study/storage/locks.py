"""One process at a time per participant: the lock a session holds (``StudyStore.lock``) and who holds it."""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
from collections.abc import Iterator

from study.errors import UserError
from study.storage.enrollment import Enrollment
from study.storage.gate import transaction
from study.storage.values import now_iso, to_json


class ParticipantLocked(UserError):
    """The participant is held by another process (a session running now, or a pilot's worker still finishing):
    what ``StudyStore.lock`` raises, so a caller can wait and try again instead of reading the message.

    code: the participant. holder: who holds them ("pid N on host, since ..."; "pid unknown" when the lock's
    row is gone).
    """

    def __init__(self, code: str, holder: str) -> None:
        super().__init__(f"{code} is being run by another process ({holder}); wait for it to end or stop it")
        self.code, self.holder = code, holder


class ParticipantLocks(Enrollment):
    """A participant's lock: an exclusive ``flock`` per code, with who holds it recorded in the ``locks`` table."""

    @contextlib.contextmanager
    def lock(self, code: str) -> Iterator[None]:
        """Hold the participant for this process: a second holder (any process, this one included) is refused
        with ``ParticipantLocked``.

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
                raise ParticipantLocked(code, who) from None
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
