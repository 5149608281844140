"""Compare the outcomes of two sets of pilot databases (old and new world settings) in distribution.

    .venv/bin/python benchmarks/compare_pilots.py --old data/old/seed0.db data/old/seed1.db data/old/seed2.db \
        --new data/fast/seed0.db data/fast/seed1.db data/fast/seed2.db

Reads only the pilot databases' ``attempts`` table (read-only). For each task and treatment of the task block
it pools the attempts of every database of a set and prints one Markdown table row: the attempts and
successes of each set, the mean completion time (s) and the mean input (the stored ``input_magnitude``) of
the successful attempts with their 95 % t intervals, whether each set's mean lies in the other's interval
(time and input apart) and Welch's t test's p value for each (the interval rule alone fails now and then
between two samples of one distribution: ``docs/pilot-findings.md`` shows it for seeds of the old world),
and the failures by reason (the reason with its numbers dropped: "tipped: decoy_bottle 47 deg" counts as
"tipped: decoy_bottle") with whether both sets failed for the same reasons. The last line says whether every
row agrees. ``docs/pilot-findings.md`` shows the table of the issue's comparison.
"""

from __future__ import annotations

import argparse
import re
import sqlite3
import statistics
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from scipy import stats

QUERY = ("SELECT task, treatment, outcome, reason, completion_time_s, input_magnitude FROM attempts "
         "WHERE block = 'task' AND outcome IN ('success', 'failure')")


@dataclass
class Cell:
    """One task and treatment of one set: successful attempts' times (s) and inputs, failure reasons."""

    times: list[float] = field(default_factory=list)
    inputs: list[float] = field(default_factory=list)
    failures: Counter[str] = field(default_factory=Counter)

    @property
    def attempts(self) -> int:
        return len(self.times) + sum(self.failures.values())


def reason_kind(reason: str | None) -> str:
    """A failure reason without its measurements: "time limit 180 s reached" -> "time limit"."""
    words = [w for w in re.split(r"\s+", (reason or "failure").strip()) if not re.fullmatch(r"[\d.]+|s|deg|reached", w)]
    return " ".join(words)


def read_cells(paths: list[Path]) -> dict[tuple[str, str], Cell]:
    cells: dict[tuple[str, str], Cell] = {}
    for path in paths:
        if not path.is_file():
            raise SystemExit(f"{path}: no such pilot database")
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = conn.execute(QUERY).fetchall()
        finally:
            conn.close()
        for task, treatment, outcome, reason, time_s, magnitude in rows:
            cell = cells.setdefault((task, treatment), Cell())
            if outcome == "success":
                cell.times.append(float(time_s))
                cell.inputs.append(float(magnitude))
            else:
                cell.failures[reason_kind(reason)] += 1
    return cells


def interval(values: list[float]) -> tuple[float, float, float]:
    """The mean and its 95 % t interval (NaN for fewer than 2 values)."""
    if len(values) < 2:
        m = values[0] if values else float("nan")
        return m, float("nan"), float("nan")
    m, sem = statistics.mean(values), statistics.stdev(values) / len(values) ** 0.5
    half = float(stats.t.ppf(0.975, len(values) - 1)) * sem
    return m, m - half, m + half


def _within(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
    return b[1] <= a[0] <= b[2] and a[1] <= b[0] <= a[2]


def _fmt(ci: tuple[float, float, float]) -> str:
    return f"{ci[0]:.1f} [{ci[1]:.1f}, {ci[2]:.1f}]"


def _yes(flag: bool) -> str:
    return "yes" if flag else "NO"


def _welch(a: list[float], b: list[float]) -> str:
    """Welch's two-sided t test's p value of two samples' means, as text ("-" for fewer than 2 each)."""
    if len(a) < 2 or len(b) < 2:
        return "-"
    return f"p {float(stats.ttest_ind(a, b, equal_var=False).pvalue):.2f}"


def _reasons(c: Counter[str]) -> str:
    return ", ".join(f"{k} {n}" for k, n in sorted(c.items())) or "none"


def compare(old: list[Path], new: list[Path]) -> bool:
    """Print the table; whether every task and treatment agrees."""
    a, b = read_cells(old), read_cells(new)
    print(f"old: {', '.join(str(p) for p in old)}")
    print(f"new: {', '.join(str(p) for p in new)}\n")
    print("| task | treatment | attempts (succ.) old / new | time s old [95 % CI] | time s new [95 % CI] | "
          "time within (p) | input old [95 % CI] | input new [95 % CI] | input within (p) | failures old | "
          "failures new | same reasons |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    agree = True
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key, Cell()), b.get(key, Cell())
        t_old, t_new, m_old, m_new = interval(x.times), interval(y.times), interval(x.inputs), interval(y.inputs)
        t_within, m_within = _within(t_old, t_new), _within(m_old, m_new)
        same = set(x.failures) == set(y.failures)
        agree &= t_within and m_within and same
        print(f"| {key[0]} | {key[1]} | {x.attempts} ({len(x.times)}) / {y.attempts} ({len(y.times)}) | "
              f"{_fmt(t_old)} | {_fmt(t_new)} | {_yes(t_within)} ({_welch(x.times, y.times)}) | "
              f"{_fmt(m_old)} | {_fmt(m_new)} | {_yes(m_within)} ({_welch(x.inputs, y.inputs)}) | "
              f"{_reasons(x.failures)} | {_reasons(y.failures)} | {_yes(same)} |")
    print(f"\nevery task and treatment within each other's 95 % interval with the same failure reasons: "
          f"{'yes' if agree else 'no'}")
    return agree


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, nargs="+", required=True, help="pilot databases of the old settings")
    parser.add_argument("--new", type=Path, nargs="+", required=True, help="pilot databases of the new settings")
    args = parser.parse_args()
    sys.exit(0 if compare(args.old, args.new) else 1)


if __name__ == "__main__":
    main()
