"""The options that choose where simulated pilots run, shared by ``sweep`` and ``calibrate``: N local worker
processes (a Dask local cluster), an existing Dask scheduler, or the local process pool without Dask
(docs/scaling.md). Not a command: ``study.cli`` does not list it."""

from __future__ import annotations

from typing import Annotated

import typer

from study.errors import UserError

WorkersOption = Annotated[int | None, typer.Option("--workers", "-n", help="Local worker processes (default: all "
                                                                            "cores).")]
SchedulerOption = Annotated[str | None, typer.Option("--scheduler", help="An existing Dask scheduler's address, "
                                                                          "e.g. tcp://10.0.0.5:8786.")]
LocalPoolOption = Annotated[bool, typer.Option("--local-pool", help="The local process pool even where Dask is "
                                                                     "installed.")]


def check_backend_options(workers: int | None, scheduler: str | None, local_pool: bool, runs: str) -> None:
    """Refuse, in one line, a worker count below 1 and a scheduler given with local options; ``runs`` names
    what the scheduler's workers would run ("the sweep", "the calibration")."""
    if workers is not None and workers < 1:
        raise UserError(f"--workers: expected a whole number >= 1, got {workers}")
    if scheduler is not None and (workers is not None or local_pool):
        raise UserError(f"--scheduler: the scheduler's workers run {runs}; give --workers / --local-pool only "
                        "without it")
