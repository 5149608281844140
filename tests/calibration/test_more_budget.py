"""A finished calibration given more rounds or more check pilots resumes: it keeps every stored simulation, runs
only the new ones, runs its check pilots again when the fit moved (and only then), and ends where a run with that
budget from the start ends. A folder made before the rounds left the fingerprint resumes too."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from study.calibration.runner import CHECKS_DIR, run_calibration
from study.calibration.spec import load_calibration
from study.errors import UserError
from tests.calibration.inline import InlineBackend

SIMULATIONS = 40
CHECKS = 3


def _toy(folder: Path, rounds: int, checks: int = CHECKS, simulations: int = SIMULATIONS) -> Path:
    """A small toy calibration file (two parameters, two fit targets, one held out) with this budget."""
    path = folder / f"toy-{rounds}-{checks}-{simulations}.toml"
    path.write_text(f"""title = "Toy, for budgets"
[simulator]
kind = "toy"
participants = 12
[parameters."population.assist_gain"]
low = 0.01
high = 0.6
[parameters."population.time_log_sd"]
low = 0.05
high = 0.8
[targets.sag_time]
statistic = "mean"
task = "pick_and_place"
treatment = "sag"
measure = "time_s"
value = 42.0
[targets.pp_time_f]
statistic = "between_f"
task = "pick_and_place"
measure = "time_s"
value = 9.0
[held_out.vosa_vs_teleop_pct]
statistic = "mean_difference_pct"
task = "shelving"
measure = "time_s"
treatment = "vosa"
reference = "teleop"
value = -28.0
[budget]
rounds = {rounds}
simulations = {simulations}
posterior_samples = 300
check_pilots = {checks}
max_epochs = 40
[seeds]
fit = 5
check = 200
""", encoding="utf-8")
    return path


def _run(path: Path, out: Path) -> tuple[int, InlineBackend]:
    backend = InlineBackend()
    result = run_calibration(path, out, backend=backend)
    return result.simulations_run, backend


def _checks(out: Path) -> dict[int, str]:
    conn = sqlite3.connect(out / "calibration.db")
    try:
        return dict(conn.execute("SELECT idx, stats FROM checks"))
    finally:
        conn.close()


def _same_result(a: Path, b: Path) -> None:
    assert np.array_equal(np.loadtxt(a / "posterior.csv", delimiter=",", skiprows=1),
                          np.loadtxt(b / "posterior.csv", delimiter=",", skiprows=1))
    table = [line for line in (a / "calibration.md").read_text().splitlines() if line.startswith("| `")]
    assert table and table == [line for line in (b / "calibration.md").read_text().splitlines()
                               if line.startswith("| `")]
    assert _checks(a) == _checks(b)


def test_a_run_given_another_round_simulates_only_that_round_and_checks_again(tmp_path: Path) -> None:
    out = tmp_path / "run"
    ran, _ = _run(_toy(tmp_path, rounds=1), out)
    assert ran == SIMULATIONS + CHECKS
    one_round_checks = _checks(out)
    (out / CHECKS_DIR / "c01").mkdir(parents=True, exist_ok=True)  # a check pilot's folder, as a pilot leaves one
    (out / CHECKS_DIR / "c01" / "pilot.db").write_bytes(b"the first fit's check pilot")

    ran, backend = _run(_toy(tmp_path, rounds=2), out)
    # Round 1's simulations are kept; round 2's are new; the fit moved, so every check pilot ran again.
    assert ran == SIMULATIONS + CHECKS and backend.calls == SIMULATIONS + CHECKS
    assert _checks(out) != one_round_checks
    assert not (out / CHECKS_DIR / "c01").exists()  # the other fit's folder is gone, not resumed
    assert f"2 round(s) of {SIMULATIONS} simulated pilots ({2 * SIMULATIONS} run in all)" in \
        (out / "calibration.md").read_text()

    whole = tmp_path / "whole"
    _run(_toy(tmp_path, rounds=2), whole)
    _same_result(out, whole)

    # Run again as it is: nothing to do, nothing run, the same checks.
    checks = _checks(out)
    ran, backend = _run(_toy(tmp_path, rounds=2), out)
    assert ran == 0 and backend.calls == 0 and _checks(out) == checks


def test_more_check_pilots_run_only_the_new_ones(tmp_path: Path) -> None:
    out = tmp_path / "run"
    _run(_toy(tmp_path, rounds=1), out)
    first = _checks(out)
    ran, _ = _run(_toy(tmp_path, rounds=1, checks=CHECKS + 2), out)
    assert ran == 2
    after = _checks(out)
    assert {i: after[i] for i in first} == first and len(after) == CHECKS + 2
    whole = tmp_path / "whole"
    _run(_toy(tmp_path, rounds=1, checks=CHECKS + 2), whole)
    _same_result(out, whole)


def test_fewer_rounds_use_the_first_ones_and_check_that_fit(tmp_path: Path) -> None:
    out = tmp_path / "run"
    _run(_toy(tmp_path, rounds=2), out)
    ran, _ = _run(_toy(tmp_path, rounds=1), out)
    assert ran == CHECKS  # no simulation: round 1 is stored; its fit is not the two rounds' one
    assert f"1 round(s) of {SIMULATIONS} simulated pilots ({SIMULATIONS} run in all)" in \
        (out / "calibration.md").read_text()
    whole = tmp_path / "whole"
    _run(_toy(tmp_path, rounds=1), whole)
    _same_result(out, whole)


def test_another_simulation_count_is_another_calibration(tmp_path: Path) -> None:
    out = tmp_path / "run"
    _run(_toy(tmp_path, rounds=1), out)
    with pytest.raises(UserError, match="holds a run of another calibration"):
        _run(_toy(tmp_path, rounds=1, simulations=SIMULATIONS + 10), out)


def test_a_folder_fingerprinted_with_the_whole_budget_resumes_with_its_checks(tmp_path: Path) -> None:
    out = tmp_path / "run"
    path = _toy(tmp_path, rounds=1)
    _run(path, out)
    spec = load_calibration(path)
    old = spec.earlier_fingerprints()[1]  # the relative protocol, the whole budget: the code before this
    conn = sqlite3.connect(out / "calibration.db")
    with conn:
        conn.execute("UPDATE meta SET value = ? WHERE key = 'fingerprint'", (old,))
        conn.execute("DELETE FROM meta WHERE key = 'checks_made_for'")  # the old code kept no such key
    conn.close()
    checks = _checks(out)

    ran, _ = _run(path, out)  # the same budget: its checks are the fit's; nothing runs
    assert ran == 0 and _checks(out) == checks
    conn = sqlite3.connect(out / "calibration.db")
    stored = dict(conn.execute("SELECT key, value FROM meta"))
    conn.close()
    assert stored["fingerprint"] == spec.fingerprint()
    assert json.loads(stored["checks_made_for"])["rounds"] == 1

    ran, _ = _run(_toy(tmp_path, rounds=2), out)  # and it takes another round like any run
    assert ran == SIMULATIONS + CHECKS
