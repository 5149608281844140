"""End to end on a generated 18-participant study, through ``vosa-study analyze``: every output written,
the right shapes, the refusals (exit 2, one line, nothing written), and the import boundary."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli import main as analysis_main
from analysis.synthetic import generate_study
from study.cli import app

pytestmark = pytest.mark.slow  # one whole analysis with figures: several seconds on a shared machine

EXPECTED_FILES = {
    "results.json", "report.md", "table1.md", "table1.tex", "table1.csv",
    *(f"{stem}.{fmt}" for stem in ("fig3_arbitration", "fig4_time_input", "fig5_preferences")
      for fmt in ("png", "pdf")),
}


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("study")
    measures, prefs = generate_study(18, seed=5)
    measures.to_csv(root / "measures.csv", index=False)
    prefs.to_csv(root / "prefs.csv", index=False)
    return root / "measures.csv", root / "prefs.csv"


@pytest.fixture(scope="module")
def analysed(study: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    measures, prefs = study
    out = tmp_path_factory.mktemp("out") / "analysis"
    result = CliRunner().invoke(app, ["analyze", str(measures), "--preferences", str(prefs), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "H1:" in result.output
    return out


def test_every_output_is_written_and_non_empty(analysed: Path) -> None:
    files = {p.name for p in analysed.iterdir()}
    assert files == EXPECTED_FILES | {".vosa-study-files.json"}  # its manifest; no temporary file left
    for name in EXPECTED_FILES:
        assert (analysed / name).stat().st_size > 500 or name.startswith("table1"), name
    assert (analysed / "fig4_time_input.png").read_bytes().startswith(b"\x89PNG")
    assert (analysed / "fig5_preferences.pdf").read_bytes().startswith(b"%PDF")


def test_results_json_has_the_documented_shape(analysed: Path) -> None:
    doc = json.loads((analysed / "results.json").read_text())
    assert doc["data"]["participants"] == 18 and doc["data"]["simulated"] == "all"
    results = doc["results"]
    assert len(results) == 3 * 9
    keys = {"task", "measure", "n", "rm_anova", "between_anova", "posthoc", "noninferiority", "friedman", "wilcoxon"}
    for r in results:
        assert keys <= set(r)
        assert set(r["rm_anova"]) >= {"F", "df1", "df2", "p", "np2", "ng2", "mauchly_W", "mauchly_p", "eps_gg", "p_gg"}
        assert (r["rm_anova"]["df1"], r["rm_anova"]["df2"]) == (2, 34)
        assert (r["between_anova"]["df1"], r["between_anova"]["df2"]) == (2, 51)
        assert [(row["a"], row["b"]) for row in r["posthoc"]] == [("Teleop", "SAG"), ("Teleop", "VOSA"),
                                                                  ("SAG", "VOSA")]
        for row in r["posthoc"]:
            assert set(row) >= {"t", "df", "p", "p_holm", "p_bonferroni", "mean_diff", "ci_low", "ci_high", "dz"}
            assert row["ci_low"] <= row["mean_diff"] <= row["ci_high"]
        ni = r["noninferiority"]
        assert (ni["treatment"], ni["reference"]) == ("VOSA", "SAG")
        assert set(ni) >= {"margin_pct", "margin", "t", "df", "p", "ci_low", "ci_high", "noninferior",
                           "smallest_margin_pct"}
        likert = r["measure"] not in ("time_s", "input_magnitude")
        assert (r["friedman"] is not None) == likert and (len(r["wilcoxon"]) == 3) == likert


def test_mean_diff_is_a_minus_b(analysed: Path, study: tuple[Path, Path]) -> None:
    doc = json.loads((analysed / "results.json").read_text())
    entry = next(r for r in doc["results"] if r["task"] == "shelving" and r["measure"] == "time_s")
    means = {t["treatment"]: t["mean"] for t in entry["treatments"]}
    for row in entry["posthoc"]:
        assert row["mean_diff"] == pytest.approx(means[row["a"]] - means[row["b"]])


def test_latex_table_has_a_consistent_column_count(analysed: Path) -> None:
    tex = (analysed / "table1.tex").read_text()
    spec = re.search(r"\\begin\{tabular\}\{([lcr]+)\}", tex)
    assert spec is not None
    columns = len(spec.group(1))
    assert columns == 2 + 7
    body = tex[tex.index(r"\toprule"):tex.index(r"\bottomrule")]
    rows = [line for line in body.splitlines() if line.rstrip().endswith(r"\\")]
    assert len(rows) == 1 + 3 * 3  # header + 3 tasks x 3 treatments
    for line in rows:
        assert line.replace(r"\&", "").count("&") == columns - 1, line
    for command in (r"\toprule", r"\midrule", r"\bottomrule", r"\end{table*}"):
        assert command in tex
    assert tex.count("{") == tex.count("}")


def test_table_csv_and_markdown_agree(analysed: Path) -> None:
    table = pd.read_csv(analysed / "table1.csv")
    assert list(table.columns) == ["task", "treatment", "item", "n", "mean", "se", "best", "significant"]
    assert len(table) == 3 * 3 * 7
    # One best treatment (or a tie) per task and item, the lowest for frustration.
    frustration = table[(table["item"] == "frustration") & (table["task"] == "deceptive_grasping")]
    assert frustration.loc[frustration["best"], "mean"].min() == frustration["mean"].min()
    md = (analysed / "table1.md").read_text()
    assert sum(line.startswith("| ") for line in md.splitlines()) == 1 + 9
    # Column titles are the protocol's labels (the paper's Table I), arrows its directions.
    assert "| Help (↑) |" in md and "| Frustration (↓) |" in md and "| Future Collab. (↑) |" in md


def test_report_states_hypotheses_and_caveats(analysed: Path) -> None:
    report = (analysed / "report.md").read_text()
    for code in ("H1", "H2", "H3", "H4", "H5"):
        assert re.search(rf"### {code}: (supported|not supported|partly supported)", report), code
    assert "F(2, 34)" in report and "**These data are simulated**" in report
    assert "Attempts: the successful attempt counted" in report
    assert "## Caveats" in report and "fig4_time_input.png" in report


def test_between_anova_and_uncorrected_options_are_stated(study: tuple[Path, Path], tmp_path: Path) -> None:
    # One task of the study is enough here (and a third of the time).
    measures = tmp_path / "pick.csv"
    full = pd.read_csv(study[0], dtype=str, keep_default_na=False)
    full[full["task"] == "pick_and_place"].to_csv(measures, index=False)
    out = tmp_path / "paper"
    result = CliRunner().invoke(app, ["analyze", str(measures), "--out", str(out), "--anova", "between",
                                      "--correction", "none", "--margin", "10", "--reference", "Teleop"])
    assert result.exit_code == 0, result.output
    report = (out / "report.md").read_text()
    assert "the paper's between-subjects one-way ANOVA" in report and "uncorrected, as the paper did" in report
    assert "F(2, 51)" in report and "fig5_preferences.png" not in report
    doc = json.loads((out / "results.json").read_text())
    assert doc["results"][0]["noninferiority"]["reference"] == "Teleop"
    assert doc["results"][0]["noninferiority"]["margin_pct"] == 10


def test_fig3_follows_the_protocol_given(study: tuple[Path, Path], tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A tidy CSV keeps no protocol: Fig. 3 is vosa's default unless --protocol names the study's; a protocol
    with another alpha function draws another curve; a wrong protocol is refused before anything is written."""
    measures = tmp_path / "pick.csv"
    full = pd.read_csv(study[0], dtype=str, keep_default_na=False)
    full[(full["task"] == "pick_and_place") & (full["measure"] == "time_s")].to_csv(measures, index=False)
    protocols = Path(__file__).resolve().parents[2] / "protocols"
    text = (protocols / "paper.toml").read_text(encoding="utf-8")
    linear = tmp_path / "linear.toml"
    linear.write_text(text.replace('alpha_function = "piecewise"', 'alpha_function = "linear"', 1)
                      .replace("alpha_low = 0.4", "alpha_low = 0.1", 1), encoding="utf-8")
    figures = {}
    for name, extra in (("default", []), ("linear", ["--protocol", str(linear)])):
        out = tmp_path / name
        result = CliRunner().invoke(app, ["analyze", str(measures), "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        figures[name] = (out / "fig3_arbitration.png").read_bytes()
    assert figures["default"] != figures["linear"]
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("alpha_max = 0.8", "alpha_max = 1.8", 1), encoding="utf-8")
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        analysis_main([str(measures), "--out", str(out), "--protocol", str(bad)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "assistance.alpha_max: expected a number > 0 and <= 1" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--alpha", "0.7"], "--alpha"),
        (["--correction", "tukey"], "--correction"),
        (["--anova", "mixed"], "--anova"),
    ],
)
def test_bad_options_exit_2_with_one_line_and_write_nothing(
    study: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        analysis_main([str(study[0]), "--out", str(out), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not out.exists()


def test_duplicates_through_vosa_study_exit_2_and_write_nothing(
    study: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from study.cli import main

    rows = study[0].read_text().splitlines()
    bad = tmp_path / "dup.csv"
    bad.write_text("\n".join([*rows, rows[1]]) + "\n")
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setattr(sys, "argv", ["vosa-study", "analyze", str(bad), "--out", str(out)])
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "duplicate rows for participant" in err and f"(lines 2, {len(rows) + 1})" in err
    assert list(out.iterdir()) == []


def test_generate_then_analyze_with_python_m(tmp_path: Path) -> None:
    csv = tmp_path / "g.csv"
    proc = subprocess.run([sys.executable, "-m", "analysis", "generate", "--participants", "6", "--out", str(csv)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "g_preferences.csv").exists()
    assert pd.read_csv(csv)["participant"].nunique() == 6


def test_analysis_never_imports_the_simulator_and_the_command_loads_light() -> None:
    code = (
        "import sys, typer, study.commands.analyze as c; c.register(typer.Typer()); "
        "heavy = [m for m in ('pandas', 'pingouin', 'matplotlib') if m in sys.modules]; "
        "import analysis.pipeline, analysis.cli, analysis.__main__; "
        "bad = [m for m in ('pybullet', 'study.worlds') if m in sys.modules]; "
        "print(heavy, bad); sys.exit(bool(heavy or bad))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "pybullet" not in proc.stdout
