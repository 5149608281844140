"""``vosa-study power SOURCE --n 6:60:6 --reps 1000 --out DIR``: how many participants each hypothesis needs.

The computation is ``analysis.power`` (resampling the source's participants and applying the report's
verdicts, beside pingouin's analytic power) and its files ``analysis.power_report``; both load when the
command runs, so ``--help`` stays light.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add ``power`` to the ``vosa-study`` app."""
    app.command("power")(power)


def power(
    source: Annotated[Path, typer.Argument(help="A study .db file, its export directory, or a tidy measures CSV.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory for power.csv, .png, .pdf, .md, .json.")],
    n: Annotated[str, typer.Option("--n", help="Participants: START:STOP:STEP (inclusive) or a list 6,12,24.")]
    = "6:60:6",
    reps: Annotated[int, typer.Option("--reps", help="Resamples per N (at least 100).")] = 1000,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed (>= 0): the same seed gives the same "
                                                            "powers.")] = 0,
    protocol: Annotated[Path | None, typer.Option(
        "--protocol", help="Protocol TOML for the design's blocks and the questionnaire items (default: the one "
                           "the source keeps).")] = None,
    alpha: Annotated[float, typer.Option(help="Significance level of every test.")] = 0.05,
    margin: Annotated[float, typer.Option(help="Non-inferiority margin, % of the reference's mean.")] = 20.0,
    correction: Annotated[str, typer.Option(help="Post-hoc p that decides: none, holm, bonferroni.")] = "none",
    attempt: Annotated[str, typer.Option(help="Attempt that counts: successful, first, last.")] = "successful",
) -> None:
    """Power of H1-H5 against N: resampling the source with the report's verdicts, and analytic (pingouin)."""
    from analysis.data import load_source
    from analysis.options import AnalysisOptions
    from analysis.power import (
        ANALYTIC_BOUND,
        RESAMPLING,
        VERDICT,
        PowerSettings,
        TestLabel,
        compute_power,
        parse_n_spec,
    )
    from analysis.power_report import power_files
    from study.outputs import claim, publish

    # The rule of export and analyze (a manifest of our own files; nothing else is ever deleted), checked
    # before a minute of resampling, not after.
    folder = claim(out, "power", "--out")
    options = AnalysisOptions(alpha=alpha, margin_pct=margin, correction=correction.lower(), attempt=attempt.lower())
    settings = PowerSettings(n_values=parse_n_spec(n), reps=reps, seed=seed, options=options)
    data = load_source(source, attempt=options.attempt, protocol=protocol)
    study = compute_power(data, settings, protocol)
    files = power_files(study, source)

    def build(tmp: Path) -> None:
        for name, content in files.items():
            (tmp / name).write_bytes(content.encode("utf-8") if isinstance(content, str) else content)

    publish(folder, build)
    typer.echo(f"power of H1-H5 from {len(data.participants)} participants of {data.source}: {reps} resamples at "
               f"N = {', '.join(map(str, study.n_grid))}")
    if study.rounded:
        typer.echo(f"  N rounded up to whole blocks of {study.plan.block}: "
                   + ", ".join(f"{a} -> {u}" for a, u in study.rounded))
    for code in ("H1", "H2", "H3", "H4", "H5"):
        if code in study.untestable:
            typer.echo(f"  {code}: cannot be tested from this source")
            continue
        n80 = study.n80[TestLabel(code, "", "", VERDICT)]
        resampled, bound = n80[RESAMPLING], n80[ANALYTIC_BOUND]
        first = f"80 % at N = {resampled}" if resampled is not None else f"80 % not reached by N = {study.n_grid[-1]}"
        floor = f"N >= {bound}" if bound is not None else "never reaches 80 %"
        typer.echo(f"  {code}: {first} (resampling); analytic bound: {floor}")
    if data.simulated in ("all", "some"):
        typer.echo("  simulated participants: these powers say nothing about people (see power.md)")
    typer.echo(f"wrote {len(files)} files to {out} (start with {out / 'power.md'})")
