"""Two processes never run one participant; a SIGKILL mid-write leaves a clean database with every commit intact."""

from __future__ import annotations

import os
import select
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from study.errors import UserError
from study.storage import ParticipantLocked, StudyStore

from .conftest import REPO

HOLDER = textwrap.dedent(
    """
    import sys, time
    from study.storage import StudyStore
    store = StudyStore.open(sys.argv[1], verify=False)
    with store.lock("P01"):
        print("locked", flush=True)
        time.sleep(60)
    """
)

WRITER = textwrap.dedent(
    """
    import sys
    from study.storage import StudyStore
    store = StudyStore.open(sys.argv[1], verify=False)
    attempt = store.begin_attempt("P01", "pick_and_place", "sag", started_at=0.0)
    writer = store.trajectory_writer(attempt, flush_interval_s=0.05)
    i = 0
    while True:
        for _ in range(50):
            writer.append({"time": i * 0.01, "ee_position": (float(i), 2.0 * i, 0.5), "alpha": (i % 10) / 10})
            i += 1
        writer.flush()
        event = store.log_event("P01", "tick", {"samples": i})
        print(f"committed {i} {event}", flush=True)
    """
)


def _spawn(script: str, db: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-c", script, str(db)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


def _read_line(proc: subprocess.Popen[str], timeout: float = 30.0) -> str:
    """The child's next stdout line; fails instead of hanging when the child goes silent or dies."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        raise AssertionError(f"no output from the child in {timeout} s")
    line = proc.stdout.readline()  # the child flushes whole lines
    if not line:
        raise AssertionError(f"child ended early: {proc.stderr.read()}")
    return line.strip()


def test_lock_refuses_a_second_holder_and_dies_with_a_killed_holder(store):
    store.enroll("P01")
    store.enroll("P02")
    holder = _spawn(HOLDER, store.path)
    try:
        assert _read_line(holder) == "locked"
        refused = rf"P01 is being run by another process \(pid {holder.pid} on "
        with pytest.raises(ParticipantLocked, match=refused) as refusal, store.lock("p01"):
            pass
        assert isinstance(refusal.value, UserError)  # one line at the command line, exit code 2
        assert refusal.value.code == "P01" and refusal.value.holder.startswith(f"pid {holder.pid} on ")
        assert store.running("P01").startswith(f"pid {holder.pid}")
        with store.lock("P02"):  # another participant is free
            pass
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
    # The killed holder's row is still in the table, but its flock died with it: a restart is not blocked.
    assert store.connection.execute("SELECT pid FROM locks WHERE code = 'P01'").fetchone()[0] == holder.pid
    assert store.running("P01") is None
    with store.lock("P01"):
        assert store.connection.execute("SELECT pid FROM locks").fetchone()[0] == os.getpid()
        # The same process, twice: refused too (flock is per open file, not per process).
        with pytest.raises(UserError, match="being run by another process"), store.lock("P01"):
            pass
    assert store.connection.execute("SELECT count(*) FROM locks").fetchone()[0] == 0
    assert "stale_lock_cleared" in [e.kind for e in store.events("P01")]


def test_sigkill_while_writing_keeps_every_committed_row(store):
    store.enroll("P01")
    store.close()
    child = _spawn(WRITER, store.path)
    try:
        last_samples = last_event = 0
        while last_samples < 3000:
            _, samples, event = _read_line(child).split()
            last_samples, last_event = int(samples), int(event)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(10)
    assert child.returncode == -signal.SIGKILL
    conn = sqlite3.connect(store.path)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = conn.execute("SELECT seq, t, ee_x, ee_y, alpha FROM trajectory ORDER BY seq").fetchall()
    conn.close()
    # Everything reported committed is there, in order and intact; the child may have committed more since.
    assert len(rows) >= last_samples
    assert [r[0] for r in rows] == list(range(len(rows)))
    assert all(r[1] == pytest.approx(r[0] * 0.01) and r[2] == r[0] and r[3] == 2 * r[0] for r in rows)
    with StudyStore.open(store.path) as again:
        assert max(e.id for e in again.events("P01")) >= last_event
        assert again.mark_interrupted_attempts("P01") == [1]


def test_a_pilot_worker_that_finds_its_participant_locked_says_so_by_the_error_type(tmp_path, monkeypatch):
    # The window between the worker's look at the lock and its session taking it: another process took the
    # participant meanwhile. The worker reports "locked" (the pilot tries again later) from ParticipantLocked.
    from study.pilot import LOCKED, prepare_pilot, run_participant

    db = tmp_path / "pilot.db"
    (code,) = prepare_pilot(db, REPO / "tests" / "study_run" / "data" / "run-short.toml", 1, 0)
    monkeypatch.setattr(StudyStore, "running", lambda self, code: None)
    with StudyStore.open(db) as holder, holder.lock(code):
        assert run_participant(str(db), code, 0) == (code, LOCKED, 0, 0)
    # Any other refusal is not a lock: it ends the worker with its own message.
    with StudyStore.open(db) as store:
        store.record_step_done(code, "session/aborted")
    with pytest.raises(UserError, match="was aborted") as other:
        run_participant(str(db), code, 0)
    assert not isinstance(other.value, ParticipantLocked)

