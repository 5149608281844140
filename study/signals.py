"""SIGTERM handled as Ctrl-C, and worker processes that end with their parent.

A service manager, ``kill PID`` or a closing terminal sends SIGTERM; it must stop the arm, keep the attempt
as interrupted and log the session's end exactly as Ctrl-C does, so the handler raises KeyboardInterrupt.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from types import FrameType
from typing import Any

PR_SET_PDEATHSIG = 1  # linux/prctl.h
ORPHAN_GRACE_S = 30.0  # after the parent died: time to stop the arm and store the attempt, then exit


def _interrupt(signum: int, frame: FrameType | None) -> None:
    # Once only: a second SIGTERM (the kernel's parent-death signal and the watch thread both send one) must
    # not break into the clean-up the first one started (stopping the arm, storing the attempt).
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt(f"signal {signum}")


_parent_pid: int | None = None


def orphaned() -> bool:
    """True in a worker (``end_with_parent``) whose parent has ended: its work can no longer be reported."""
    return _parent_pid is not None and os.getppid() != _parent_pid


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (a temporary file named after a pid that is gone was left by a kill)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # it exists, as another user's
    return True


def terminate_as_interrupt() -> Any:
    """From now on SIGTERM raises KeyboardInterrupt in the main thread (call it from the main thread); returns
    the handler it replaced, for ``signal.signal`` to put back."""
    return signal.signal(signal.SIGTERM, _interrupt)


def end_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Make this (worker) process end when ``parent_pid`` ends, even on the parent's SIGKILL.

    On Linux the kernel sends SIGTERM at the parent's death (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon
    thread also checks that the parent is still ours, sends SIGTERM to this process when not (handled as
    Ctrl-C: the arm stops, the attempt is kept as interrupted) and exits hard after ``ORPHAN_GRACE_S``.
    """
    global _parent_pid
    _parent_pid = parent_pid
    terminate_as_interrupt()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watch thread below still ends the worker
    if os.getppid() != parent_pid:  # the parent died before the kernel was told
        os.kill(os.getpid(), signal.SIGTERM)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(ORPHAN_GRACE_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
