"""Kill a command the way a power cut or ``kill -9`` would: the command and every process it started, at once,
with no chance to clean up, once it has got as far as the test needs."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def sigkill_group_when(command: Sequence[str], cwd: Path, ready: Callable[[], bool], timeout_s: float,
                       what: str) -> None:
    """Run ``command`` in a session of its own, poll ``ready()`` every 0.2 s (at most ``timeout_s`` seconds),
    then SIGKILL the whole process group. Fails if the command ended before it could be killed."""
    proc = subprocess.Popen(list(command), cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + timeout_s
        while not ready() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert proc.poll() is None, f"{what} ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
