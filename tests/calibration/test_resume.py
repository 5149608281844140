"""A calibration killed mid-run (SIGKILL of the real command, on a Dask local cluster) and run again ends with
the same posterior, fitted values, check statistics and report table as an uninterrupted run, and its report's
wall time counts the killed run's too."""

from __future__ import annotations

import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from study.calibration.runner import run_calibration
from tests.calibration.inline import InlineBackend
from tests.support.kill import sigkill_group_when

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
SLOW = Path(__file__).parent / "files" / "slow_toy.toml"


def _results(out: Path) -> int:
    db = out / "calibration.db"
    if not db.is_file():
        return 0
    conn = sqlite3.connect(db, timeout=5)
    try:
        return int(conn.execute("SELECT count(*) FROM simulations WHERE stats IS NOT NULL").fetchone()[0])
    except sqlite3.Error:
        return 0
    finally:
        conn.close()


def _wall_s(out: Path) -> float:
    conn = sqlite3.connect(out / "calibration.db", timeout=5)
    try:
        row = conn.execute("SELECT value FROM meta WHERE key = 'wall_s'").fetchone()
        return float(row[0]) if row is not None else 0.0
    finally:
        conn.close()


def _table(report: str) -> list[str]:
    return [line for line in report.splitlines() if line.startswith("| `")]


def test_a_killed_calibration_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "study", "calibrate", str(SLOW), "--out", str(killed), "--workers", "1"]
    # The command and its Dask workers, killed once the first round's results are in, with no chance to clean up.
    sigkill_group_when(command, REPO, lambda: _results(killed) >= 10, 240, "the calibration")
    cut = _results(killed)
    assert 10 <= cut < 120  # killed mid-run: the first round's results kept, the rest not run
    assert not (killed / "calibration.md").exists()
    killed_s = _wall_s(killed)
    assert killed_s > 0  # the killed run's time up to its last stored result counts
    resumed = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{124 - cut} simulation(s) run now" in resumed.stderr.replace("\n", " ")

    # The report's total is both runs', more than the resumed one's own.
    header = (killed / "calibration.md").read_text()
    total_min, last_min = (float(m) for m in re.search(r"([0-9.]+) min of wall time in all its runs \(([0-9.]+) min "
                                                       r"in the last", header).groups())
    assert total_min == pytest.approx(_wall_s(killed) / 60, abs=0.051) and _wall_s(killed) > killed_s
    # Both minutes are rounded to 0.1 in the header: their difference can be off by twice the rounding.
    assert total_min >= last_min + killed_s / 60 - 0.101

    whole = run_calibration(SLOW, tmp_path / "whole", backend=InlineBackend())
    assert np.array_equal(np.loadtxt(killed / "posterior.csv", delimiter=",", skiprows=1).reshape(-1, 1),
                          np.loadtxt(tmp_path / "whole" / "posterior.csv", delimiter=",", skiprows=1).reshape(-1, 1))
    def fitted(folder: Path) -> list[str]:  # the same file but for the date each run wrote it
        return [line for line in (folder / "fitted.toml").read_text().splitlines() if not line.startswith("date = ")]

    assert fitted(killed) == fitted(tmp_path / "whole") and "[population]" in fitted(killed)
    report = _table((tmp_path / "whole" / "calibration.md").read_text())
    assert _table((killed / "calibration.md").read_text()) == report and report
    assert whole.simulations_run == 124
