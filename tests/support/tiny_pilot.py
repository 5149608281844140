"""The real ``vosa-study pilot`` on the one-grasp test protocol, as an experimenter types it, and what the pilot
stored of its settings: shared by the tests of what a pilot is started with (population, world settings)."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "tests" / "sweep" / "protocols" / "tiny.toml"  # one grasp, three treatments: seconds a participant


def run_tiny_pilot(cwd: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """One simulated participant of TINY on one worker, into ``cwd``'s p.db and out/, with ``args`` added and
    only ``env`` beyond a bare environment (no VOSA_SIM_SETTINGS unless given)."""
    return subprocess.run([sys.executable, "-m", "study", "pilot", "--participants", "1", "--jobs", "1",
                           "--protocol", str(TINY), "--db", "p.db", "--out", "out", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", **(env or {})})


def pilot_event(db: Path) -> dict[str, Any]:
    """The settings the pilot in ``db`` stored when it started (its ``pilot_started`` event's payload)."""
    conn = sqlite3.connect(db)
    try:
        (payload,) = conn.execute("SELECT payload FROM events WHERE kind = 'pilot_started'").fetchone()
    finally:
        conn.close()
    return dict(json.loads(payload))
