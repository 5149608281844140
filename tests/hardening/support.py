"""The real ``vosa-study`` process for the hardening cases where the process matters: closed or unwritable
standard streams, pipes that close, files that would block."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def vosa(args: list[str], cwd: Path, redirect: str = "", timeout: float = 120.0,
         pipe_to: str | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m study ARGS`` from this checkout in ``cwd`` through bash, with the shell ``redirect``
    (e.g. ``>&-``, ``</dev/null``); ``pipe_to``: a shell command its standard output is piped into, the
    command's own exit status then being the last line of stdout."""
    command = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "study", *args])
    script = f"{command} {redirect}"
    if pipe_to is not None:
        script = f"{command} {redirect} | {pipe_to}; echo \"${{PIPESTATUS[0]}}\""
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "200"}
    return subprocess.run(["bash", "-c", script], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def one_line(stderr: str) -> str:
    """The single non-empty line of ``stderr`` (an assertion error shows everything when there are more)."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    return lines[0]
