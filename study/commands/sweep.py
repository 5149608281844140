"""``vosa-study sweep``: many simulated pilots over a grid of settings, then where each hypothesis holds.

    vosa-study sweep SWEEP.toml --out DIR [--workers N | --scheduler ADDRESS] [--local-pool]

The sweep file names the base protocol, optionally a base population file, the participants per cell, the seed
and the factors (docs/sensitivity.md). Participants run on Dask distributed (a local cluster of N worker
processes, or an existing scheduler; docs/scaling.md), or on the local process pool without Dask. Interrupted,
the same command continues where it stopped. Heavy imports happen when the command runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from study.commands.backend_options import (
    LocalPoolOption,
    SchedulerOption,
    WorkersOption,
    check_backend_options,
)
from study.terminal import console as terminal_console

if TYPE_CHECKING:
    from rich.console import Console

    from study.sweeps.cells import Cell
    from study.sweeps.runner import SweepSummary


def register(app: typer.Typer) -> None:
    app.command("sweep")(sweep)


def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="The sweep file (TOML): protocol, participants, seed, factors.")],
    out: Annotated[Path, typer.Option("--out", help="The sweep's folder: cells, sweep.csv, sweep.md, heat maps.")],
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    local_pool: LocalPoolOption = False,
) -> None:
    """Run a simulated pilot per cell of a grid of settings, then the sensitivity report."""
    from study.sweeps.backends import probe_scheduler
    from study.sweeps.runner import plan_checked, sweep_lock
    from study.sweeps.spec import load_sweep

    check_backend_options(workers, scheduler, local_pool, "the sweep")
    spec = load_sweep(sweep_file)
    console = terminal_console(stderr=True)
    if scheduler is not None:
        probe_scheduler(scheduler)
    # Every mistake is refused before the estimate, the progress bar and any cell's file; the estimate is
    # shown once this sweep holds the folder (a second sweep into it is refused in one line).
    estimate: list[str] = []
    cells = plan_checked(spec, out, estimate.append)
    with sweep_lock(out):
        console.print(f"Sweep {sweep_file}: {estimate[0]}, into {out}/")
        summary = _run_with_progress(console, sweep_file, out, cells, workers, scheduler, local_pool)
    console.print(f"{len(summary.cells)} cell(s); {summary.participants_run} participant session(s) run now, in "
                  f"{summary.wall_s / 60:.1f} min. Simulated data.", highlight=False)
    report = next((f for f in summary.files if f.name == "sweep.md"), None)
    console.print(f"Summary: {report}; table: {out / 'sweep.csv'}; cells: {out / 'cells'}/", highlight=False)


def _run_with_progress(console: Console, sweep_file: Path, out: Path, cells: list[Cell], workers: int | None,
                       scheduler: str | None, local_pool: bool) -> SweepSummary:
    """``run_sweep`` under the console's progress bars (participants, cells finished, cells analysed)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from study.sweeps.backends import Backend
    from study.sweeps.runner import SweepProgress, run_sweep

    columns = (TextColumn("{task.description:<12}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("left"), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        people = bar.add_task("participants", total=None)
        finished = bar.add_task("cells", total=len(cells))
        analysed = bar.add_task("analysed", total=len(cells))

        def show(p: SweepProgress) -> None:
            bar.update(people, completed=p.participants_done, total=p.participants_total)
            bar.update(finished, completed=p.cells_done, total=p.cells_total)
            bar.update(analysed, completed=p.cells_analysed)

        def announce(backend: Backend) -> None:
            console.print(f"Running on {backend.description}.", highlight=False)
            if backend.dashboard:
                console.print(f"Dask dashboard: {backend.dashboard}", highlight=False)

        try:
            return run_sweep(sweep_file, out, workers=workers, scheduler=scheduler, local_pool=local_pool,
                             progress=show, announce=announce, planned=cells)
        except KeyboardInterrupt:
            console.print("\nSweep interrupted: the data are kept; run the same command again to continue.")
            raise typer.Exit(130) from None
