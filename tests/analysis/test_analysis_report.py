"""Hypotheses, Table I marks, the report's caveats, Fig. 3's curve, APA formatting and atomic writes, on
small in-memory studies (no figures rendered, fast)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import apa
from analysis.data import tidy_from_frame
from analysis.figures import Arbitration, alpha_curve, study_arbitration
from analysis.hypotheses import evaluate
from analysis.io import write_atomic
from analysis.options import AnalysisOptions
from analysis.report import build_report, caveats
from analysis.results import analyze, results_json
from analysis.synthetic import generate_study
from analysis.tables import likert_table
from study.errors import ConfigError
from vosa.arbitration import make_alpha_function

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"


def frame(values: dict[tuple[str, str, str], list[float]]) -> pd.DataFrame:
    """Tidy rows as strings from {(task, treatment, measure): one value per participant}."""
    rows = []
    for (task, treatment, measure), vals in values.items():
        for i, v in enumerate(vals):
            rows.append({"participant": f"P{i:02d}", "task": task, "treatment": treatment, "measure": measure,
                         "value": "" if v is None or np.isnan(v) else str(v)})
    return pd.DataFrame(rows)


def study(values: dict[tuple[str, str, str], list[float]], options: AnalysisOptions | None = None):
    return analyze(tidy_from_frame(frame(values), "test.csv"), options or AnalysisOptions())


def test_a_missing_task_makes_its_hypotheses_untestable_and_says_why() -> None:
    rng = np.random.default_rng(0)
    values = {("pick_and_place", t, "time_s"): list(rng.normal(m, 5, 12)) for t, m in
              (("teleop", 100), ("sag", 80), ("vosa", 80))}
    hypotheses = {h.code: h for h in evaluate(study(values))}
    assert hypotheses["H3"].verdict == "cannot be tested"
    assert "the data have no task 'deceptive_grasping'" in hypotheses["H3"].claims[0].text
    assert hypotheses["H2"].verdict == "cannot be tested"
    assert "no measure 'input_magnitude'" in hypotheses["H2"].claims[0].text
    assert hypotheses["H1"].verdict in ("supported", "partly supported (1 of 2 claims)")


def test_h1_supported_when_vosa_is_faster_than_teleop_and_close_to_sag() -> None:
    rng = np.random.default_rng(1)
    base = rng.normal(0, 8, 18)
    values = {("pick_and_place", t, "time_s"): list(m + base + rng.normal(0, 3, 18)) for t, m in
              (("Teleop", 120), ("SAG", 80), ("VOSA", 81))}
    h1 = evaluate(study(values))[0]
    assert h1.verdict == "supported", [c.text for c in h1.claims]
    assert "repeated-measures ANOVA F(" in h1.claims[0].text and "the data support a margin of" in h1.claims[1].text


def test_a_significant_difference_the_wrong_way_does_not_support() -> None:
    rng = np.random.default_rng(2)
    base = rng.normal(0, 5, 18)
    values = {("deceptive_grasping", t, "time_s"): list(m + base + rng.normal(0, 3, 18)) for t, m in
              (("teleop", 60), ("sag", 50), ("vosa", 90))}
    claim = evaluate(study(values))[2].claims[0]
    assert claim.holds is False and "goes the other way" in claim.text


def test_likert_marks_best_and_significant() -> None:
    rng = np.random.default_rng(3)
    values = {}
    for t, m in (("teleop", 2.0), ("sag", 2.3), ("vosa", 6.0)):
        values[("shelving", t, "recognition")] = list(np.clip(np.rint(m + rng.normal(0, 0.5, 18)), 1, 7))
        values[("shelving", t, "frustration")] = list(np.clip(np.rint(8 - m + rng.normal(0, 0.5, 18)), 1, 7))
    table = likert_table(study(values)).set_index(["treatment", "item"])
    assert bool(table.loc[("vosa", "recognition"), "best"]) and bool(table.loc[("vosa", "recognition"),
                                                                                "significant"])
    assert not table.loc[("teleop", "recognition"), "significant"]  # it differs from vosa only, not from sag
    assert bool(table.loc[("vosa", "frustration"), "best"])  # the lowest frustration is the best
    assert table.loc[("vosa", "recognition"), "se"] == pytest.approx(
        np.std(values[("shelving", "vosa", "recognition")], ddof=1) / np.sqrt(18))


def test_report_caveats_name_dropped_participants_and_sphericity() -> None:
    rng = np.random.default_rng(4)
    values = {("shelving", t, "time_s"): list(rng.normal(m, 5, 10)) for t, m in
              (("teleop", 100), ("sag", 90), ("vosa", 85))}
    values[("shelving", "vosa", "time_s")][3] = float("nan")
    results = study(values)
    text = "\n".join(caveats(results))
    assert "P03 from shelving (time_s): no value for vosa" in text
    assert "do not say whether participants are simulated" in text
    report = build_report(results, evaluate(results), "", [])
    assert "### H1: cannot be tested" in report and "## Caveats" in report
    assert '"dropped": [\n        {\n          "participant": "P03"' in results_json(results)


def test_simulated_data_are_stated_in_the_report() -> None:
    measures, _ = generate_study(6, seed=1)
    # One task and measure are enough to carry the flag; the whole study would take seconds.
    measures = measures[(measures["task"] == "shelving") & (measures["measure"] == "time_s")]
    results = analyze(tidy_from_frame(measures.reset_index(drop=True), "gen.csv"), AnalysisOptions())
    assert results.data.simulated == "all"
    assert "**These data are simulated**" in build_report(results, evaluate(results), "", [])


def test_fig3_without_a_protocol_is_vosas_default_piecewise_function() -> None:
    c, alpha = alpha_curve(study_arbitration(None))
    at = dict(zip(np.round(c, 3), alpha, strict=True))
    assert at[0.2] == 0.0 and at[0.55] == pytest.approx(0.4) and at[0.9] == pytest.approx(0.8)
    _, sig = alpha_curve(Arbitration("sigmoid", {"midpoint": 0.55, "steepness": 20.0}))
    assert np.all(np.diff(sig) >= 0) and sig.max() < 0.8


@pytest.mark.parametrize(("assistance", "function", "params", "alpha_max"), [
    ('alpha_function = "linear"\nalpha_low = 0.1\nalpha_high = 0.6\nalpha_max = 0.6', "linear",
     {"low": 0.1, "high": 0.6}, 0.6),
    ('alpha_function = "sigmoid"\nalpha_midpoint = 0.35\nalpha_steepness = 9.0\nalpha_max = 0.9', "sigmoid",
     {"midpoint": 0.35, "steepness": 9.0}, 0.9),
    ('alpha_function = "piecewise"\nalpha_low = 0.2\nalpha_high = 0.5\nalpha_max = 1.0', "piecewise",
     {"low": 0.2, "high": 0.5}, 1.0),
])
def test_fig3_is_drawn_from_the_studys_protocol(assistance: str, function: str, params: dict[str, float],
                                               alpha_max: float) -> None:
    """A protocol with a non-default alpha function and parameters gives a Fig. 3 curve equal to that
    function, computed by vosa.arbitration (the code the assistance runs)."""
    text = (PROTOCOLS / "paper.toml").read_text(encoding="utf-8")
    block = re.search(r"\[assistance\][^\n]*\n(.*?)\n\[", text, flags=re.S)
    assert block is not None
    kept = [line for line in block.group(1).splitlines() if not line.startswith(("alpha_", "#"))]
    edited = text.replace(block.group(1), "\n".join([*kept, assistance]))
    arbitration = study_arbitration(("variant.toml", edited))
    assert (arbitration.function, dict(arbitration.params), arbitration.alpha_max) == (function, params, alpha_max)
    c, alpha = alpha_curve(arbitration)
    expected = make_alpha_function(function, alpha_max, **params)
    assert alpha.tolist() == [expected(float(x)) for x in c]
    assert alpha.tolist() != alpha_curve(study_arbitration(None))[1].tolist()
    assert "variant.toml" in arbitration.source


def test_fig3_from_a_protocol_with_a_wrong_assistance_key_is_a_config_error() -> None:
    text = (PROTOCOLS / "paper.toml").read_text(encoding="utf-8").replace("alpha_max = 0.8", "alpha_maxx = 0.8", 1)
    with pytest.raises(ConfigError, match=r"assistance\.alpha_maxx"):
        study_arbitration(("variant.toml", text))


def test_fig3_reads_only_the_assistance_table_of_a_kept_protocol() -> None:
    """A protocol kept by an older study may not validate as a whole under this version (here a table this
    version no longer knows): Fig. 3 still draws its arbitration, as the items are still read."""
    text = (PROTOCOLS / "paper.toml").read_text(encoding="utf-8").replace(
        "alpha_max = 0.8", "alpha_max = 0.7", 1) + '\n[retired_table]\nold_key = 1\n'
    assert study_arbitration(("old.toml", text)).alpha_max == 0.7


def test_apa_formatting() -> None:
    assert apa.p_value(0.0004) == "p < .001" and apa.p_value(0.0342) == "p = .034" and apa.p_value(1.0) == "p > .999"
    assert apa.unit_interval(0.2345) == ".23" and apa.df_value(34.0) == "34" and apa.df_value(23.78) == "23.78"
    test = {"F": 5.14, "df1": 2.0, "df2": 51.0, "p": 0.009, "np2": 0.17}
    assert apa.anova(test, "between") == "F(2, 51) = 5.14, p = .009, ηp² = .17"


def test_write_atomic_replaces_whole_files_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "results.json"
    write_atomic(target, "old")
    write_atomic(target, b"new bytes")
    assert target.read_bytes() == b"new bytes"
    with pytest.raises(TypeError):
        write_atomic(target, 42)  # type: ignore[arg-type]
    assert target.read_bytes() == b"new bytes"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_options_are_checked() -> None:
    assert AnalysisOptions().problems() == []
    problems = AnalysisOptions(alpha=0.6, margin_pct=0, attempt="best").problems()
    assert [p.split(":")[0] for p in problems] == ["--alpha", "--margin", "--attempt"]


def test_an_output_path_that_is_a_file_is_refused(tmp_path: Path) -> None:
    from analysis.pipeline import prepare_output
    from study.errors import UserError

    (tmp_path / "taken").write_text("x")
    with pytest.raises(UserError, match="a file, not a folder"):
        prepare_output(tmp_path / "taken")
    assert prepare_output(tmp_path / "new").path == tmp_path / "new"


def _all_failed(task: str, treatment: str | None = None) -> pd.DataFrame:
    """A generated study whose time and input attempts in ``task`` (under ``treatment``, or every one) all
    failed: those cells have no attempt that counts."""
    measures, _ = generate_study(18, 5)
    measures = measures.astype(str)
    failed = measures["measure"].isin(["time_s", "input_magnitude"]) & (measures["task"] == task)
    if treatment is not None:
        failed &= measures["treatment"] == treatment
    measures.loc[failed, "outcome"] = "failure: time limit (420 s)"
    return measures.reset_index(drop=True)


def test_a_task_where_every_attempt_failed_is_reported_as_such():
    results = analyze(tidy_from_frame(_all_failed("shelving"), "gen.csv"), AnalysisOptions())
    h3 = evaluate(results)[2]
    text = " ".join(c.text for c in h3.claims)
    assert "no attempt in shelving succeeded (all 54 participant x treatment trials failed)" in text
    assert "no measure" not in text


def test_a_treatment_where_every_attempt_failed_is_reported_as_such_and_fig4_draws_without_a_warning():
    import warnings

    from analysis.figures import figure_measures

    results = analyze(tidy_from_frame(_all_failed("pick_and_place", "VOSA"), "gen.csv"), AnalysisOptions())
    h1 = evaluate(results)[0]
    assert all("no attempt under VOSA in pick_and_place succeeded (all 18 participants' attempts failed)" in c.text
               for c in h1.claims), [c.text for c in h1.claims]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's "No artists with labels found to put in legend"
        fig = figure_measures(results)
    [legend] = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert sorted(t.get_text() for t in legend.get_texts()) == ["SAG", "Teleop", "VOSA"]
