"""The analysis's command line: ``vosa-study analyze`` (registered by ``study/commands/analyze.py``) and
``python -m analysis [analyze] SOURCE --out DIR`` / ``python -m analysis generate --participants 18 --out
FILE.csv``. Light at import (typer only): pandas, pingouin and matplotlib load when a command runs."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from analysis.options import AnalysisOptions
from study.errors import UserError


def analyze(
    source: Annotated[Path, typer.Argument(help="A tidy measures CSV, an export directory, or a study .db file.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory for results.json, Table I, figures, report.md.")],
    preferences: Annotated[Path | None, typer.Option(
        "--preferences", help="Preference CSV (participant, task, preference); replaces an export's own.")] = None,
    alpha: Annotated[float, typer.Option(help="Significance level of every test.")] = 0.05,
    correction: Annotated[str, typer.Option(help="Post-hoc p that decides: none, holm, bonferroni.")] = "none",
    margin: Annotated[float, typer.Option(help="Non-inferiority margin, % of the reference's mean.")] = 20.0,
    anova: Annotated[str, typer.Option(help="Omnibus test: rm (repeated measures) or between (paper's).")] = "rm",
    treatment: Annotated[str, typer.Option(help="Treatment tested for non-inferiority.")] = "vosa",
    reference: Annotated[str, typer.Option(help="Reference treatment of the non-inferiority test.")] = "sag",
    attempt: Annotated[str, typer.Option(help="Attempt that counts: successful, first, last.")] = "successful",
    protocol: Annotated[Path | None, typer.Option(
        "--protocol", help="The study's protocol TOML, in place of the one SOURCE keeps (an export's materials/, a "
        "database): its questionnaire items are analysed and its [assistance] table draws Fig. 3. A tidy CSV keeps "
        "none: without this option it gets protocols/paper.toml's items and vosa's default arbitration.")] = None,
) -> None:
    """Analyse a study: ANOVAs, post-hoc and non-inferiority tests, Table I, Fig. 3-5 and report.md."""
    from analysis.pipeline import REPORT, run_analysis

    options = AnalysisOptions(
        alpha=alpha, correction=correction.lower(), margin_pct=margin, anova=anova.lower(), treatment=treatment,
        reference=reference, attempt=attempt.lower(),
    )
    written, results, hypotheses = run_analysis(source, out, options, preferences=preferences, protocol=protocol)
    typer.echo(f"analysed {len(results.data.participants)} participants from {results.data.source}")
    for h in hypotheses:
        typer.echo(f"  {h.code}: {h.verdict}")
    typer.echo(f"wrote {len(written)} files to {out} (start with {out / REPORT})")


def generate(
    out: Annotated[Path, typer.Option("--out", "-o", help="The tidy measures CSV to write.")],
    participants: Annotated[int, typer.Option("--participants", "-n", help="How many participants.")] = 18,
    seed: Annotated[int, typer.Option(min=0, help="Random seed (>= 0; the same seed gives the same study).")] = 0,
    preferences_out: Annotated[Path | None, typer.Option(
        help="Preference CSV to write (default: FILE_preferences.csv beside --out).")] = None,
) -> None:
    """Write a generated (simulated) study as a tidy CSV plus a preference CSV, to try ``analyze`` on."""
    from analysis.io import write_atomic
    from analysis.synthetic import generate_study

    if participants < 2:
        raise UserError(f"--participants: expected at least 2, got {participants}")
    if out.suffix.lower() != ".csv":
        raise UserError(f"--out {out}: expected a file name ending in .csv")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: the folder {out.parent} does not exist")
    prefs_path = preferences_out or out.with_name(f"{out.stem}_preferences.csv")
    measures, prefs = generate_study(participants, seed)
    write_atomic(out, measures.to_csv(index=False, lineterminator="\n"))
    write_atomic(prefs_path, prefs.to_csv(index=False, lineterminator="\n"))
    typer.echo(f"wrote {len(measures)} rows for {participants} simulated participants to {out}, preferences to "
               f"{prefs_path}")
    typer.echo(f"try: vosa-study analyze {out} --preferences {prefs_path} --out out/analysis")


app = typer.Typer(
    name="python -m analysis",
    help="Analyse a VOSA study (analyze) or write a generated one to try it on (generate).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("analyze")(analyze)
app.command("generate")(generate)


def main(argv: list[str] | None = None) -> None:
    """``python -m analysis``: ``analyze`` is the default command, so ``python -m analysis SOURCE --out DIR``
    works as well as ``python -m analysis analyze SOURCE --out DIR``. A ``UserError`` prints one line and
    exits with code 2."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] not in ("analyze", "generate") and not args[0].startswith("-"):
        args.insert(0, "analyze")
    try:
        app(args=args, prog_name="python -m analysis")
    except UserError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
