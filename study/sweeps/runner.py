"""Running a sweep: every cell a pilot, every participant a task, then the aggregate.

``run_sweep`` (``vosa-study sweep``):

1. reads the sweep file and plans every cell, validating each cell's derived protocol and scenes
   (``study.sweeps.cells``): a mistake is refused before anything is written or run;
2. writes each cell's folder ``DIR/cells/<id>/`` (protocol, scenes, ``cell.json``) and prepares its pilot
   (``study.pilot.prepare_pilot``: the database ``pilot.db`` with the seed and the cell's operator population,
   simulated participants enrolled up to the sweep's count);
3. runs every unfinished participant through ``study.pilot.run_participant`` (the pilot's own session code)
   on a backend (``study.sweeps.backends``: Dask, or the local process pool), driven by
   ``study.pilot.run_participants`` as the pilot is;
4. analyses each cell as soon as its participants have finished, as a task on the same workers (cached,
   ``study.sweeps.aggregate``), and writes ``sweep.csv``, ``sweep_claims.csv``, ``sweep.md`` and the heat maps.

Resuming: a killed sweep run again skips every finished participant (a participant cut off resumes at its
first step not done, its interrupted attempt replayed with the same seed) and every cell whose aggregate is
cached under its inputs' key. Worker output goes to ``DIR/workers.log``.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.errors import UserError
from study.pilot import ParticipantJob, prepare_pilot, run_participants
from study.sweeps.aggregate import CellAggregate, aggregate_cell, write_sweep_outputs
from study.sweeps.backends import Backend, make_backend
from study.sweeps.cells import PROTOCOL_FILE, Cell, materialise, plan_cells
from study.sweeps.spec import SweepSpec, load_sweep

CELLS_DIR = "cells"
DB_FILE = "pilot.db"
LOG_FILE = "workers.log"
SWEEP_COPY = "sweep.toml"


@dataclass(frozen=True)
class SweepProgress:
    """Where a sweep stands: participants finished of all, cells whose participants have all finished, and
    cells analysed (each as soon as its participants have finished)."""

    participants_done: int
    participants_total: int
    cells_done: int
    cells_total: int
    cells_analysed: int = 0


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep run did: the cells (grid order), their aggregates, the files written, wall seconds, and
    how many participants this run ran (0 for a sweep already done)."""

    cells: tuple[Cell, ...]
    aggregates: tuple[CellAggregate, ...]
    files: tuple[Path, ...]
    wall_s: float
    participants_run: int


def cell_folder(out_dir: Path, cell: Cell) -> Path:
    """A cell's folder: ``DIR/cells/<cell id>``."""
    return out_dir / CELLS_DIR / cell.id


def prepare_cells(spec: SweepSpec, out_dir: Path) -> tuple[list[Cell], dict[str, list[str]], dict[str, list[str]]]:
    """Plan and write every cell and its pilot. Returns (cells, {cell id: every code}, {cell id: codes with
    steps left})."""
    from study.storage import StudyStore

    cells = plan_cells(spec)  # everything validated before anything is written
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--out {out_dir}: exists and is not a directory; expected a directory for the sweep")
    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(spec.path, out_dir / SWEEP_COPY)
    codes, todo = {}, {}
    for cell in cells:
        folder = cell_folder(out_dir, cell)
        protocol = materialise(cell, folder, spec)
        db = folder / DB_FILE
        codes[cell.id] = prepare_pilot(db, protocol, spec.participants, spec.seed, cell.population)
        with StudyStore.open(db, verify=False) as store:
            todo[cell.id] = [c for c in codes[cell.id]
                             if (p := store.progress(c)).steps_done < p.steps_total]
    return cells, codes, todo


def run_sweep(
    sweep_path: Path | str,
    out_dir: Path | str,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    local_pool: bool = False,
    backend: Backend | None = None,
    progress: Callable[[SweepProgress], None] | None = None,
    announce: Callable[[Backend], None] | None = None,
) -> SweepSummary:
    """Run (or resume) the sweep in ``sweep_path`` into ``out_dir`` (see the module docstring).

    workers: local worker processes (default: every core). scheduler: an existing Dask scheduler's address.
    local_pool: the local process pool even where Dask is installed. backend: one made by the caller (tests,
    benchmarks), used instead and left open. progress: called about twice a second. announce(backend): once
    the backend is up (the console prints its description and the dashboard). Raises ConfigError / UserError
    on bad input before anything runs.
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    spec = load_sweep(sweep_path)
    cells, codes, todo = prepare_cells(spec, out_dir)
    jobs = [ParticipantJob(str(cell_folder(out_dir, c) / DB_FILE), code, spec.seed)
            for c in cells for code in todo[c.id]]
    left = {c.id: len(todo[c.id]) for c in cells}
    by_db = {str(cell_folder(out_dir, c) / DB_FILE): c.id for c in cells}
    total = sum(len(v) for v in codes.values())
    done = [total - len(jobs)]

    analyses: dict[str, Future[Any]] = {}
    aggregates: list[CellAggregate] = []

    def analysed() -> int:
        return len(aggregates) + sum(1 for f in analyses.values() if f.done())

    def tick() -> None:
        if progress is not None:
            progress(SweepProgress(done[0], total, sum(1 for n in left.values() if n == 0), len(cells), analysed()))

    def analyse(cell: Cell, on: Backend) -> None:
        folder = cell_folder(out_dir, cell)
        analyses[cell.id] = on.call(aggregate_cell, folder, folder / DB_FILE, folder / PROTOCOL_FILE)

    tick()
    if jobs:
        own = backend is None
        active = backend or make_backend(workers, scheduler, out_dir / LOG_FILE, local_pool)
        by_id = {c.id: c for c in cells}

        def on_done(job: ParticipantJob) -> None:
            done[0] += 1
            cell_id = by_db[job.db_path]
            left[cell_id] -= 1
            if left[cell_id] == 0:
                analyse(by_id[cell_id], active)  # on the workers, while the other cells run

        try:
            if announce is not None:
                announce(active)
            for cell in cells:
                if left[cell.id] == 0:
                    analyse(cell, active)
            run_participants(active.submit, jobs, active.capacity, out_dir / LOG_FILE, on_done=on_done,
                             on_tick=tick)
            while analysed() < len(cells):
                wait([f for f in analyses.values() if not f.done()], timeout=0.5, return_when=FIRST_COMPLETED)
                tick()
            results = [analyses[c.id].result() for c in cells]
        except BaseException:
            for future in analyses.values():
                future.cancel()
            raise
        finally:
            if own:
                active.close()
        analyses.clear()
        aggregates.extend(results)
        tick()
    else:
        # Nothing left to run (a finished sweep run again): the cached aggregates are read here.
        for cell in cells:
            folder = cell_folder(out_dir, cell)
            aggregates.append(aggregate_cell(folder, folder / DB_FILE, folder / PROTOCOL_FILE))
            tick()
    files = write_sweep_outputs(out_dir, spec, cells, aggregates)
    return SweepSummary(tuple(cells), tuple(aggregates), tuple(files), time.perf_counter() - started, len(jobs))
