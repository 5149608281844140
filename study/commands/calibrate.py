"""``vosa-study calibrate``: fit the simulated participants to a study's published results; ``fit-responses``:
the response model alone, on pilots already run.

    vosa-study calibrate CALIBRATION.toml --out DIR [--workers N | --scheduler ADDRESS] [--local-pool]
    vosa-study fit-responses CALIBRATION.toml PILOT.db [PILOT.db ...] --out responses.toml

The calibration file names the simulator, the free parameters and their priors, the targets (and the held-out
ones), the budget and the seeds (docs/calibration.md). Simulated pilots run on the sweep engine's backends (Dask
distributed on a local cluster or an existing scheduler, or the local process pool). Interrupted, the same
command continues where it stopped. Heavy imports happen when the command runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from study.commands.backend_options import (
    LocalPoolOption,
    SchedulerOption,
    WorkersOption,
    check_backend_options,
)
from study.errors import UserError


def register(app: typer.Typer) -> None:
    app.command("calibrate")(calibrate)
    app.command("fit-responses")(fit_responses_command)


def calibrate(
    calibration_file: Annotated[Path, typer.Argument(help="The calibration file (TOML): simulator, parameters, "
                                                          "targets, budget, seeds.")],
    out: Annotated[Path, typer.Option("--out", help="The run's folder: calibration.db, calibration.md, "
                                                    "fitted.toml, posterior.csv.")],
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    local_pool: LocalPoolOption = False,
) -> None:
    """Fit the simulated population to the file's targets, then report every target (calibration.md)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

    from study.calibration.runner import CalibrationProgress, run_calibration
    from study.calibration.spec import load_calibration
    from study.sweeps.backends import Backend
    from study.terminal import console as terminal_console

    check_backend_options(workers, scheduler, local_pool, "the calibration")
    spec = load_calibration(calibration_file)  # every mistake refused before anything runs
    console = terminal_console(stderr=True)  # paths and names as written, never markup
    console.print(f"Calibration {spec.source}: {len(spec.parameters)} parameter(s), {len(spec.targets)} fit "
                  f"target(s), {len(spec.held_out)} held out; {spec.budget.rounds} round(s) of "
                  f"{spec.budget.simulations} simulated pilots, then {spec.budget.check_pilots} check pilots, "
                  f"into {out}/", highlight=False)
    columns = (TextColumn("{task.description:<28}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        tasks: dict[str, TaskID] = {}

        def show(p: CalibrationProgress) -> None:
            if p.phase not in tasks:
                tasks[p.phase] = bar.add_task(p.phase, total=p.total)
            bar.update(tasks[p.phase], completed=p.done, total=p.total)

        def announce(backend: Backend) -> None:
            console.print(f"Running on {backend.description}.", highlight=False)
            if backend.dashboard:
                console.print(f"Dask dashboard: {backend.dashboard}", highlight=False)

        try:
            result = run_calibration(calibration_file, out, workers=workers, scheduler=scheduler,
                                     local_pool=local_pool, progress=show, announce=announce)
        except KeyboardInterrupt:
            console.print("\nCalibration interrupted: what ran is kept; run the same command again to continue.")
            raise typer.Exit(130) from None
    fitted = ", ".join(f"{k} = {v:.4g}" for k, v in result.fitted.items())
    console.print(f"{result.simulations_run} simulation(s) run now, in {result.wall_s / 60:.1f} min. Fitted: "
                  f"{fitted}. Simulated data.", highlight=False)
    console.print(f"Report: {out / 'calibration.md'}; fitted population: {out / 'fitted.toml'}", highlight=False)


def fit_responses_command(
    calibration_file: Annotated[Path, typer.Argument(help="The calibration file whose Likert targets to fit.")],
    databases: Annotated[list[Path], typer.Argument(help="Pilot databases whose simulated answers (and their "
                                                         "features) to fit on.")],
    out: Annotated[Path, typer.Option("--out", help="The fitted response model (TOML) to write.")],
) -> None:
    """Fit the response model (an ordered probit per item) to the file's Likert targets, offline."""
    from analysis.io import write_atomic
    from study.calibration.responses import fit_responses, fitted_model, likert_cells, read_answers, responses_toml
    from study.calibration.spec import load_calibration

    spec = load_calibration(calibration_file)
    cells = likert_cells(spec)
    if not cells:
        raise UserError(f"{spec.source}: has no Likert targets (a mean of a questionnaire item) to fit the "
                        "response model to")
    if out.exists() and out.is_dir():
        raise UserError(f"--out {out}: is a folder; expected the path of a TOML file to write")
    records = read_answers(databases)
    if not records:
        raise UserError(f"{databases[0]}: holds no simulated answers (a pilot database has them)")
    fits = fit_responses(records, cells, prior_sd=spec.response_prior_sd)
    header = (f"Fitted by vosa-study fit-responses from {spec.path.name} on {len(databases)} pilot database(s), "
              f"{len(records)} simulated answers: the [responses] table a pilot reads.")
    write_atomic(out, responses_toml(fitted_model(fits), fits, header))
    for f in fits:
        worst = max(abs(paper - model) for _, _, paper, model in f.cells)
        typer.echo(f"{f.item}: {len(f.cells)} cell(s), largest |paper - model| {worst:.2f} scale points"
                   + ("" if f.converged else " (did not converge)"))
    typer.echo(f"Wrote {out}")
