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

import contextlib
import fcntl
import os
import shutil
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.errors import UserError, environment_error
from study.outputs import OutputFolder, claim, record
from study.pilot import BYTES_PER_PARTICIPANT, ParticipantJob, prepare_pilot, run_participants
from study.sweeps.aggregate import CellAggregate, aggregate_cell, write_sweep_outputs
from study.sweeps.backends import Backend, make_backend, probe_scheduler
from study.sweeps.cells import PROTOCOL_FILE, Cell, materialise, plan_cells
from study.sweeps.spec import SweepSpec, load_sweep

CELLS_DIR = "cells"
DB_FILE = "pilot.db"
LOG_FILE = "workers.log"
SWEEP_COPY = "sweep.toml"
LOCK_FILE = ".sweep.lock"
OUTPUT_FILES: tuple[str, ...] = ("sweep.csv", "sweep_claims.csv", "sweep.md")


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


def claim_sweep_folder(out_dir: Path) -> OutputFolder:
    """The sweep's folder by the rule of every output folder (``study.outputs``): new, empty or an earlier
    sweep's, never a file of the user's overwritten; its manifest is written before anything else."""
    folder = claim(out_dir, "sweep", "--out", owned=(CELLS_DIR,))
    return record(folder, [SWEEP_COPY, LOG_FILE, LOCK_FILE, f"{CELLS_DIR}/"])


_HELD: set[Path] = set()  # the sweep folders this process holds (the command's lock is run_sweep's too)


@contextlib.contextmanager
def sweep_lock(out_dir: Path) -> Iterator[None]:
    """Hold the sweep folder for this run: a second sweep into the same folder is refused (both would run
    the same participants and each report them as its own). Re-entered freely by the process holding it."""
    key = out_dir.resolve()
    if key in _HELD:
        yield
        return
    try:
        fd = os.open(out_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise environment_error(exc) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"--out {out_dir}: another sweep is running into this folder; wait for it to end (or "
                            "stop it), then run again: it continues where that one stopped") from None
        _HELD.add(key)
        try:
            yield
        finally:
            _HELD.discard(key)
    finally:
        os.close(fd)


def check_disk(spec: SweepSpec, out_dir: Path) -> None:
    """Refuse (UserError) a sweep whose sessions' data would not fit on the disk holding ``out_dir``, at the
    pilot's low estimate per participant."""
    folder = next((p for p in (out_dir, *out_dir.parents) if p.is_dir()), Path("."))
    need, free = spec.sessions * BYTES_PER_PARTICIPANT, shutil.disk_usage(folder).free
    if need > free:
        raise UserError(f"{spec.source}: {spec.cell_count} cell(s) x {spec.participants} participant(s) need about "
                        f"{need / 1e9:.1f} GB, but {folder} has {free / 1e9:.1f} GB free; sweep fewer cells or "
                        "participants, or free some space (nothing was written)")


def plan_checked(spec: SweepSpec, out_dir: Path, estimate: Callable[[str], None] | None = None) -> list[Cell]:
    """Every cell planned and validated, the output folder and the disk checked, ``estimate`` told what the
    sweep will run, and then the folder's manifest written: the first write of a sweep, after every refusal
    it can meet."""
    claim(out_dir, "sweep", "--out", owned=(CELLS_DIR,))  # before the planning's minutes, not after
    cells = plan_cells(spec)
    check_disk(spec, out_dir)
    if estimate is not None:
        estimate(f"{len(cells)} cell(s) x {spec.participants} participant(s) = {spec.sessions} session(s), about "
                 f"{spec.sessions * BYTES_PER_PARTICIPANT / 1e9:.2f} GB of data")
    claim_sweep_folder(out_dir)
    return cells


def prepare_cells(spec: SweepSpec, out_dir: Path, cells: list[Cell] | None = None,
                  ) -> tuple[list[Cell], dict[str, list[str]], dict[str, list[str]]]:
    """Write every cell and its pilot (``cells`` from ``plan_checked``; planned here when None). Returns
    (cells, {cell id: every code}, {cell id: codes with steps left})."""
    from study.storage import StudyStore

    if cells is None:
        cells = plan_checked(spec, out_dir)
    shutil.copyfile(spec.path, out_dir / SWEEP_COPY)
    codes, todo = {}, {}
    for cell in cells:
        folder = cell_folder(out_dir, cell)
        protocol = materialise(cell, folder, spec)
        db = folder / DB_FILE
        codes[cell.id] = prepare_pilot(db, protocol, spec.participants, spec.seed, cell.population,
                                       spec.population_file)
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
    planned: list[Cell] | None = None,
) -> SweepSummary:
    """Run (or resume) the sweep in ``sweep_path`` into ``out_dir`` (see the module docstring).

    workers: local worker processes (default: every core). scheduler: an existing Dask scheduler's address.
    local_pool: the local process pool even where Dask is installed. backend: one made by the caller (tests,
    benchmarks), used instead and left open. progress: called about twice a second. announce(backend): once
    the backend is up (the console prints its description and the dashboard). planned: the cells as
    ``plan_checked`` gave them (the command plans before its progress bar), else planned here. Raises
    ConfigError / UserError on bad input before anything is written or runs.
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    spec = load_sweep(sweep_path)
    if planned is None:
        if scheduler is not None and backend is None:
            probe_scheduler(scheduler)  # a wrong address is refused before the cells are written
        planned = plan_checked(spec, out_dir)
    with sweep_lock(out_dir):
        return _run_locked(spec, out_dir, planned, started, workers, scheduler, local_pool, backend, progress,
                           announce)


def _run_locked(
    spec: SweepSpec, out_dir: Path, planned: list[Cell], started: float, workers: int | None, scheduler: str | None,
    local_pool: bool, backend: Backend | None, progress: Callable[[SweepProgress], None] | None,
    announce: Callable[[Backend], None] | None,
) -> SweepSummary:
    cells, codes, todo = prepare_cells(spec, out_dir, planned)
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
    # Listed before they are written (the heat maps, named by the hypotheses, once written).
    manifest = record(claim_sweep_folder(out_dir), list(OUTPUT_FILES))
    files = write_sweep_outputs(out_dir, spec, cells, aggregates)
    record(manifest, [f.relative_to(out_dir).as_posix() for f in files])
    return SweepSummary(tuple(cells), tuple(aggregates), tuple(files), time.perf_counter() - started, len(jobs))
