"""``sweep`` and ``calibrate`` choose where their pilots run with one set of options
(study.commands.backend_options): a worker count below 1, or a scheduler given with local options, is refused
in one line before the file is read and before anything is written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FILES = {"sweep": ROOT / "protocols/sweeps/quick.toml", "calibrate": ROOT / "protocols/calibrations/paper.toml"}
RUNS = {"sweep": "the sweep", "calibrate": "the calibration"}


@pytest.mark.parametrize("command", sorted(FILES))
@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--workers", "0"], "--workers: expected a whole number >= 1, got 0"),
        (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], "--scheduler: the scheduler's workers run {runs}"),
        (["--scheduler", "tcp://127.0.0.1:8786", "--local-pool"], "--scheduler: the scheduler's workers run {runs}"),
    ],
)
def test_backend_options_are_refused_in_one_line_before_anything_is_written(
    tmp_path: Path, command: str, options: list[str], message: str
) -> None:
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "study", command, str(FILES[command]), "--out", str(out), *options],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2, result
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and message.format(runs=RUNS[command]) in lines[0], result
    assert not out.exists()
