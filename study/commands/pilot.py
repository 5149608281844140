"""``vosa-study pilot``: run the whole protocol with simulated participants, then the analysis (design 3.7).

    vosa-study pilot --participants 18 [--protocol protocols/paper.toml] [--seed 0] [--jobs J]
                     [--population protocols/populations/paper.toml] [--world-settings full|fast]
                     [--db data/<study>_pilot.db] [--out data/<study>_pilot]

Without ``--population`` the simulated participants are the hand-set population (``Population()``, the same
as ``protocols/populations/hand-set.toml``): the command's defaults are the code's, so a pilot, a sweep cell
without a population file and the tests all mean the same people; ``make pilot`` names the fitted file.
``--world-settings`` names the simulated world's settings preset (``study.worlds.sim_settings``; default the
environment's ``VOSA_SIM_SETTINGS``, else the default preset); the pilot stores it and every worker builds its
world from the stored name, so a resumed pilot never changes world mid-way.

Interrupting it (Ctrl-C) stops every worker's arm and keeps the data; the same command continues where it
stopped. The heavy parts (PyBullet, the analysis) are imported when the command runs.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from study.errors import UserError
from study.terminal import console as terminal_console

DEFAULT_PROTOCOL = Path("protocols/paper.toml")


def register(app: typer.Typer) -> None:
    app.command("pilot")(pilot)


def pilot(
    participants: Annotated[int, typer.Option("--participants", "-n", help="Simulated participants to run.")],
    protocol: Annotated[Path, typer.Option("--protocol", help="The study protocol (TOML).")] = DEFAULT_PROTOCOL,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Pilot seed (>= 0): the same seed gives the same "
                                                            "people.")] = 0,
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", help="Worker processes (default: all cores).")] = None,
    db: Annotated[Path | None, typer.Option("--db", help="Pilot database (default: data/<study>_pilot.db).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Analysis folder (default: data/<study>_pilot/).")] = None,
    population: Annotated[Path | None, typer.Option(
        "--population", help="A population file (TOML, protocols/populations/): who the simulated participants "
                             "are (default: the hand-set population).")] = None,
    world_settings: Annotated[str | None, typer.Option(
        "--world-settings", help="The simulated world's settings preset, full or fast (default: VOSA_SIM_SETTINGS, "
                                 "else the default preset).")] = None,
) -> None:
    """Enroll N simulated participants, run each through the real session, then export and analyse the data."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from study.pilot import MAX_PARTICIPANTS, check_pilot_settings, default_paths, run_pilot
    from study.population_file import load_population_file
    from study.simulated import Population
    from study.worlds.sim_settings import default_settings, preset

    if not 1 <= participants <= MAX_PARTICIPANTS:
        raise UserError(f"--participants: expected a whole number from 1 to {MAX_PARTICIPANTS:,}, got {participants}")
    if jobs is not None and jobs < 1:
        raise UserError(f"--jobs: expected a whole number >= 1, got {jobs}")
    if not protocol.is_file():
        raise UserError(f"--protocol {protocol}: no such file; expected a protocol TOML such as {DEFAULT_PROTOCOL}")
    population_file = None if population is None else load_population_file(population)
    world = default_settings() if world_settings is None else preset(world_settings.strip(), "--world-settings")
    default_db, default_out = default_paths(protocol)
    db_path, out_dir = db or default_db, out or default_out
    n_jobs = jobs or os.cpu_count() or 1
    if db_path.exists():
        from study.storage import StudyStore

        # A damaged or foreign database, or a pilot started with another seed or population: one line, before
        # the header.
        with StudyStore.open(db_path, protocol) as store:
            check_pilot_settings(store, seed, population_file.population if population_file else Population(),
                                 population_file, world=world)
    console = terminal_console(stderr=True)
    who = "the hand-set population" if population_file is None else f"population {population}"
    console.print(f"Pilot of {protocol}: {participants} simulated participant(s) of {who}, {n_jobs} worker(s), "
                  f"seed {seed}, world settings {world.name}; database {db_path}, analysis into {out_dir}/",
                  highlight=False)
    columns = (TextColumn("steps"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("left"),
               TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("pilot", total=None)

        def show(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            summary = run_pilot(participants, protocol, db_path, out_dir, seed=seed, jobs=n_jobs, progress=show,
                                population_file=population_file, world=world)
        except KeyboardInterrupt:
            console.print("\nPilot interrupted: every arm is stopped and the data are kept; run the same command "
                          "again to continue.")
            raise typer.Exit(130) from None
    console.print(f"{len(summary.completed)} of {len(summary.participants)} simulated participants finished in "
                  f"{summary.wall_s / 60:.1f} min.", highlight=False)
    if summary.analysis_files:
        report = next((f for f in summary.analysis_files if f.name == "report.md"), summary.analysis_files[0])
        console.print(f"Analysis: {report} (export: {summary.export_dir}). All participants are marked simulated.",
                      highlight=False)
        for line in summary.headline:
            console.print(f"  {line}", highlight=False)
