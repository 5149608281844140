"""``vosa-study pilot`` at the edge: bad input gets one line and exit code 2, and nothing is written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _pilot(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "study", "pilot", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--participants", "0"], "--participants: expected a whole number from 1 to 10,000, got 0"),
        (["--participants", "99999999999999999999"], "from 1 to 10,000, got 99999999999999999999"),
        (["--participants", "2", "--jobs", "0"], "--jobs: expected a whole number >= 1, got 0"),
        (["--participants", "2", "--protocol", "nope.toml"], "--protocol nope.toml: no such file"),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path: Path, args: list[str], expected: str) -> None:
    result = _pilot(*args, "--db", str(tmp_path / "p.db"), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and expected in lines[0]
    assert list(tmp_path.iterdir()) == []
