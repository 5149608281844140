"""SIGTERM is Ctrl-C for a real ``vosa-study run``; the pilot's workers end with their parent; ``pilot -n`` is
bounded."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.study_run.cli_driver import Cli, command
from tests.study_run.helpers import DATA, make_store
from tests.study_run.test_run_e2e import db_rows, run_args, wait_until

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def test_sigterm_mid_attempt_stops_the_arm_keeps_the_attempt_and_logs_the_end(tmp_path):
    db = make_store(tmp_path)
    cli = Cli(*run_args(db), "--pace", "realtime")
    cli.wait_for("Practice 1 of 1, attempt 1")
    cli.send("")
    wait_until(lambda: db_rows(db, "SELECT count(*) FROM attempts WHERE outcome IS NULL")[0][0] == 1, cli)
    time.sleep(0.3)  # into the control loop
    cli.proc.send_signal(signal.SIGTERM)
    assert cli.finish() == 130, cli.output
    assert "The arm is stopped. The attempt is kept as interrupted" in cli.output
    assert "Traceback" not in cli.output
    assert db_rows(db, "SELECT outcome FROM attempts") == [("interrupted",)]
    kinds = [k for (k,) in db_rows(db, "SELECT kind FROM events WHERE code = 'P01' ORDER BY id")]
    assert kinds[-2:] == ["attempt_interrupted", "session_interrupted"], kinds
    assert db_rows(db, "PRAGMA integrity_check") == [("ok",)]


def _children(pid: int) -> set[int]:
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.add(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_killing_the_pilots_main_process_ends_every_worker(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [*command(), "pilot", "-n", "2", "--jobs", "2", "--protocol", str(REPO / "protocols" / "pilot-short.toml"),
         "--db", str(tmp_path / "p.db"), "--out", str(tmp_path / "out")],
        cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    workers: set[int] = set()
    while time.monotonic() < deadline and len(workers) < 2:
        workers = _children(proc.pid)
        time.sleep(0.2)
    assert len(workers) >= 2, "the pilot started no workers"
    # The workers are in their sessions (their database connections are open) before the kill.
    while time.monotonic() < deadline and not db_rows(tmp_path / "p.db", "SELECT count(*) FROM attempts")[0][0]:
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not [w for w in workers if _alive(w)], "a worker survived its pilot"
    assert db_rows(tmp_path / "p.db", "PRAGMA integrity_check") == [("ok",)]


def test_a_pilot_the_disk_cannot_hold_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    import shutil

    from study.errors import UserError
    from study.pilot import prepare_pilot

    monkeypatch.setattr(shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**9, 10**9 - 10**6, 10**6))
    with pytest.raises(UserError, match=r"needs about 10\.0 GB"):
        prepare_pilot(tmp_path / "p.db", DATA / "run-short.toml", 5000, 0)
    assert list(tmp_path.iterdir()) == []

