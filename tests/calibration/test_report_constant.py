"""The report names the fit targets the posterior left out of its input (every simulation gave them one value)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.calibration.report import write_report
from study.calibration.spec import load_calibration

TOY = Path(__file__).parent / "files" / "toy.toml"


def test_the_report_names_the_targets_left_out_of_the_posteriors_input(tmp_path: Path) -> None:
    spec = load_calibration(TOY)
    rng = np.random.default_rng(0)
    samples = rng.random((200, len(spec.parameters))) * 0.5 + 0.05
    fitted = {p.name: float(np.median(samples[:, j])) for j, p in enumerate(spec.parameters)}
    checks = np.array([[t.value for t in spec.all_targets]] * spec.budget.check_pilots)
    write_report(spec, tmp_path, samples, fitted, checks, 300, 60.0, uncovered_targets=["sag_time"])
    report = (tmp_path / "calibration.md").read_text()
    line = next(line for line in report.splitlines() if line.startswith("Left out of the posterior's input"))
    assert "`sag_time`" in line and "`pp_time_f`" not in line
    write_report(spec, tmp_path, samples, fitted, checks, 300, 60.0)
    assert "Left out of the posterior's input" not in (tmp_path / "calibration.md").read_text()
