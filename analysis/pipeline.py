"""``analyze``: read a source, run every test, and write results.json, Table I, the figures and report.md.

Everything is computed and rendered in memory first; only then is anything written: the files go into a
temporary folder that replaces the earlier analysis as a whole (``study.outputs``). Bad input or a full disk
therefore leaves the output folder as it was (or absent: never an empty folder), and a folder holding files
the analysis did not write is refused, so nothing of the user's is ever deleted.
"""

from __future__ import annotations

from pathlib import Path

from analysis.data import load_source
from analysis.figures import figure_arbitration, figure_measures, figure_preferences, render, study_arbitration
from analysis.hypotheses import Hypothesis, evaluate
from analysis.measures import treatment_key
from analysis.options import AnalysisOptions
from analysis.report import build_report
from analysis.results import StudyResults, analyze, results_json
from analysis.tables import likert_table, table_csv, table_latex, table_markdown
from study.errors import UserError
from study.outputs import OutputFolder, claim, publish

RESULTS_JSON = "results.json"
TABLE1 = "table1"
FIG3, FIG4, FIG5 = "fig3_arbitration", "fig4_time_input", "fig5_preferences"
REPORT = "report.md"


def prepare_output(out_dir: str | Path) -> OutputFolder:
    """The output folder, checked before anything is computed: new, empty, or an earlier analysis (its own
    files only); anything else is refused with one line."""
    return claim(out_dir, "analysis", "--out")


def run_analysis(
    source: str | Path, out_dir: str | Path, options: AnalysisOptions | None = None,
    preferences: str | Path | None = None, protocol: str | Path | None = None,
) -> tuple[list[Path], StudyResults, list[Hypothesis]]:
    """Analyse SOURCE (tidy CSV, export directory or .db) into ``out_dir``. ``protocol``: a protocol TOML in
    place of the one SOURCE keeps: the questionnaire items the data hold (``analysis.data.load_source``) and
    the arbitration Fig. 3 draws.

    Returns (the files written, the results, the hypotheses). Raises ``UserError`` on bad input or options,
    before anything is written.
    """
    options = options or AnalysisOptions()
    problems = options.problems()
    if problems:
        raise UserError(problems[0])
    out = prepare_output(out_dir)
    data = load_source(source, preferences=preferences, attempt=options.attempt, protocol=protocol)
    # Read before any test runs: a protocol whose [assistance] table is wrong is refused before the work.
    arbitration = study_arbitration(data.protocol)
    for flag, name in (("--treatment", options.treatment), ("--reference", options.reference)):
        if treatment_key(name) not in data.treatments:
            present = ", ".join(data.spell(t) for t in data.treatments)
            raise UserError(f"{flag} {name}: no such treatment in {data.source}; expected one of {present}")
    results = analyze(data, options)
    hypotheses = evaluate(results)
    table = likert_table(results)
    md_table = table_markdown(results, table)
    files: dict[str, str | bytes] = {
        RESULTS_JSON: results_json(results),
        f"{TABLE1}.md": md_table,
        f"{TABLE1}.tex": table_latex(results, table),
        f"{TABLE1}.csv": table_csv(table),
    }
    figures = {FIG3: figure_arbitration(arbitration)}
    if any(e.measure_key in ("time_s", "input_magnitude") for e in results.entries):
        figures[FIG4] = figure_measures(results)
    if data.preferences is not None and not data.preferences.empty:
        figures[FIG5] = figure_preferences(data)
    for stem, fig in figures.items():
        for fmt, content in render(fig).items():
            files[f"{stem}.{fmt}"] = content
    files[REPORT] = build_report(results, hypotheses, md_table, [f"{stem}.png" for stem in figures])

    def build(tmp: Path) -> None:
        for name, content in files.items():
            (tmp / name).write_bytes(content.encode("utf-8") if isinstance(content, str) else content)

    written = publish(out, build)
    return written, results, hypotheses
