"""The calibration report's figure: every target on the fit's scale, a far-off one clipped at the edge; its table
says over how many pilots an interval is when some pilots cannot give the statistic."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.calibration.report import FIGURE_LIMIT, TargetRow, figure
from study.calibration.spec import Target


def _row(statistic: str, value: float, checks: list[float], se: float | None = None) -> TargetRow:
    target = Target(id=f"t_{statistic}", statistic=statistic, keys={}, value=value, se=se, source="a test",
                    held_out=False)
    low, median, high = np.quantile(checks, [0.05, 0.5, 0.95])
    return TargetRow(target, float(median), float(low), float(high), len(checks))


def test_a_p_value_far_below_the_papers_is_clipped_and_the_others_keep_their_scale() -> None:
    p_values = [1e-9, 1e-8, 1e-7, 1e-6]  # the paper's .03 is about 4 log-SDs of these above them
    means = [75.0, 78.0, 80.0, 83.0]  # around the paper's 78.8
    rows = [_row("posthoc_p", 0.03, p_values), _row("mean", 78.8, means, se=2.0)]
    fig = figure(rows, np.array([p_values, means]).T)
    ax = fig.axes[0]
    assert ax.get_xlim() == (-FIGURE_LIMIT - 0.5, FIGURE_LIMIT + 0.5)
    xs = [x for line in ax.get_lines()[:-1] for x in line.get_xdata()]  # the last line is the paper's axvline
    assert all(abs(x) <= FIGURE_LIMIT for x in xs)
    # The p-value's interval is on the log scale, so clipped at the edge, not -1470 scales away as on raw p.
    p_line = ax.get_lines()[0].get_xdata()
    assert min(p_line) == -FIGURE_LIMIT
    # The mean's interval is (75.45 - 78.8) / 2 to (82.55 - 78.8) / 2 SEs: unclipped.
    mean_line = ax.get_lines()[2].get_xdata()
    assert np.allclose(mean_line, [(np.quantile(means, 0.05) - 78.8) / 2.0, (np.quantile(means, 0.95) - 78.8) / 2.0])


def test_an_interval_over_some_of_the_pilots_says_over_how_many() -> None:
    from study.calibration.report import _table, target_rows
    from study.calibration.spec import load_calibration

    spec = load_calibration(Path(__file__).parent / "files" / "toy.toml")
    checks = np.ones((4, len(spec.all_targets)))
    checks[1:, 0] = np.nan  # one pilot of four gives the first target (no one it is a mean among, elsewhere)
    lines = _table(target_rows(spec, checks), len(checks))
    assert "| [1, 1] (1 of 4 pilots) |" in lines[2]
    assert all("pilots)" not in line for line in lines[3:])
