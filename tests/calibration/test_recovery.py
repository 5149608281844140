"""Parameter recovery: calibrating the toy simulator on its own statistics at known parameters puts the known
values inside the posterior's 90 % intervals, and the run's report lists every target as it came out."""

from __future__ import annotations

import json
import re
import sqlite3
import tomllib
from pathlib import Path

import numpy as np
import pytest

from study.calibration.runner import CalibrationResult, run_calibration
from study.calibration.simulators import ToySimulator
from study.calibration.spec import load_calibration
from study.calibration.statistics import compute_all
from tests.calibration.inline import InlineBackend

TOY = Path(__file__).parent / "files" / "toy.toml"
TRUTH = {"population.time_log_sd": 0.35, "population.assist_gain": 0.3}
OBSERVED_SEED = 7


@pytest.fixture(scope="module")
def recovered(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, CalibrationResult]:
    spec = load_calibration(TOY)
    # The file's "paper" values are the toy's statistics at the known parameters (seed 7): recomputed here.
    observed = compute_all([t.mapping() for t in spec.targets], ToySimulator(18).tables(TRUTH, OBSERVED_SEED))
    text = TOY.read_text()
    for target, value in zip(spec.targets, observed, strict=True):
        text = re.sub(rf"(\[targets\.{target.id}\][^\[]*?value = )[-0-9.]+", rf"\g<1>{value:.6g}", text)
    tmp = tmp_path_factory.mktemp("toy")
    path = tmp / "toy.toml"
    path.write_text(text.replace("simulations = 300", "simulations = 250"))
    assert [t.value for t in load_calibration(path).targets] == pytest.approx(observed, rel=1e-5)
    out = tmp / "run"
    return out, run_calibration(path, out, backend=InlineBackend())


def test_the_known_parameters_lie_inside_the_posterior_intervals(recovered: tuple[Path, CalibrationResult]) -> None:
    _, result = recovered
    for j, p in enumerate(result.spec.parameters):
        low, high = np.quantile(result.samples[:, j], [0.05, 0.95])
        assert low < TRUTH[p.name] < high, (p.name, low, high)
        # Informative: narrower than the prior by far for the parameter the statistics pin down.
        if p.name == "population.assist_gain":
            assert high - low < 0.3 * (p.high - p.low)
    assert result.fitted["population.assist_gain"] == pytest.approx(0.3, abs=0.06)


def test_the_held_out_target_never_enters_the_fit(recovered: tuple[Path, CalibrationResult]) -> None:
    out, result = recovered
    conn = sqlite3.connect(out / "calibration.db")
    try:
        fit_rows = [json.loads(s) for (s,) in conn.execute("SELECT stats FROM simulations")]
        check_rows = [json.loads(s) for (s,) in conn.execute("SELECT stats FROM checks")]
    finally:
        conn.close()
    assert len(fit_rows) == 250 and {len(r) for r in fit_rows} == {len(result.spec.population_targets)}
    assert {len(r) for r in check_rows} == {len(result.spec.all_targets)}  # only the check pilots compute it
    assert [t.id for t in result.spec.held_out] == ["vosa_preferred"]


def test_the_report_lists_every_target_with_the_paper_value_and_the_simulated_interval(
    recovered: tuple[Path, CalibrationResult],
) -> None:
    out, result = recovered
    report = (out / "calibration.md").read_text()
    assert "These data are simulated" in report
    assert result.checks.shape == (10, len(result.spec.all_targets))
    fit_section, held_section = report.split("## Held-out targets")
    for j, target in enumerate(result.spec.all_targets):
        values = result.checks[:, j]
        low, median, high = np.quantile(values, [0.05, 0.5, 0.95])
        section = held_section if target.held_out else fit_section
        line = next(line for line in section.splitlines() if line.startswith(f"| `{target.id}` |"))
        assert f"{median:.3g}" in line and f"[{low:.3g}, {high:.3g}]" in line
        assert ("held out" if target.held_out else "fitted (population)") in line
        assert ("yes" if low <= target.value <= high else "**no**") in line
    inside = sum(1 for j, t in enumerate(result.spec.targets)
                 if np.quantile(result.checks[:, j], 0.05) <= t.value <= np.quantile(result.checks[:, j], 0.95))
    assert f"For {inside} of {len(result.spec.targets)} fit targets" in report
    assert (out / "calibration.png").stat().st_size > 10_000 and (out / "calibration.pdf").is_file()
    fitted = tomllib.loads((out / "fitted.toml").read_text())  # a population file's layout, the toy's fields
    assert set(fitted["population"]) == {"time_log_sd", "assist_gain"}
    assert fitted["population"]["assist_gain"] == pytest.approx(result.fitted["population.assist_gain"], rel=1e-5)
    budget = result.spec.budget
    assert fitted["source"]["kind"] == "calibration"
    assert fitted["source"]["simulations_run"] == budget.rounds * budget.simulations
    samples = np.loadtxt(out / "posterior.csv", delimiter=",", skiprows=1)
    assert samples.shape == (1000, 2) and np.allclose(samples, result.samples, atol=1e-6)


def test_a_finished_run_run_again_simulates_nothing_and_ends_the_same(
    recovered: tuple[Path, CalibrationResult],
) -> None:
    out, result = recovered
    backend = InlineBackend()
    again = run_calibration(out / "calibration.toml", out, backend=backend)
    assert again.simulations_run == 0 and backend.calls == 0
    assert np.array_equal(again.samples, result.samples) and np.array_equal(again.checks, result.checks)
