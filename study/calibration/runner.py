"""Running a calibration: rounds of simulated pilots and neural posterior estimation, check pilots, the report.

``run_calibration`` (``vosa-study calibrate``):

1. reads and checks the calibration file (``study.calibration.spec``): a mistake is refused before anything is
   written or run; opens the run's record ``DIR/calibration.db`` (``study.calibration.state``: a different
   calibration into the same folder is refused);
2. per round: draws the round's parameters (round 1 from the prior, later rounds from the truncated posterior)
   and their pilot seeds, stores them, runs every simulation that has no result yet on a backend of the sweep
   engine (``study.sweeps.backends``: Dask distributed on a local cluster of ``--workers`` processes or on an
   existing ``--scheduler``, or the local process pool), storing each result as it arrives, then trains the
   posterior on every simulation so far (``study.calibration.inference``);
3. draws the final posterior's samples (``posterior.csv``); the fitted parameters are their medians
   (``fitted.toml``);
4. runs ``check_pilots`` pilots at the fitted parameters with seeds check, check + 1, ... and computes every
   target's statistic on each, the held-out ones included (only here, never in the fit);
5. fits the response model against the fit targets' Likert cell means on the check pilots' stored features
   (``study.calibration.responses``; pilot simulator only), recomputes every target that depends on the
   answers on the check pilots re-answered out of sample (``study.calibration.reanswer``; cross-fitted over
   ``[response_fit] folds`` folds: each pilot by the model fitted on the other folds' pilots), and writes
   ``calibration.md`` with its figure (``study.calibration.report``).

Resuming: every draw and result is in ``calibration.db``; run again, the same command runs only what has no
result (a simulated pilot cut off resumes in its own database) and, the training being seeded, ends with the
same posterior and report as an uninterrupted run. Worker output goes to ``DIR/workers.log``.
"""

from __future__ import annotations

import contextlib
import hashlib
import shutil
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.io import write_atomic
from study.calibration.inference import Posterior, draw_prior
from study.calibration.simulators import run_simulation
from study.calibration.spec import CalibrationSpec, Target, display, load_calibration
from study.calibration.state import CalibrationState
from study.calibration.statistics import transformed
from study.sweeps.backends import Backend, make_backend

if TYPE_CHECKING:
    from study.responses import ResponseModel

LOG_FILE = "workers.log"
FILE_COPY = "calibration.toml"
POSTERIOR_FILE = "posterior.csv"
FITTED_FILE = "fitted.toml"
SIMULATIONS_DIR = "simulations"
CHECKS_DIR = "checks"


@dataclass(frozen=True)
class CalibrationProgress:
    """Where a run stands: its phase ("round 1 of 2", "check pilots"), simulations done of that phase's."""

    phase: str
    done: int
    total: int


@dataclass(frozen=True)
class CalibrationResult:
    """What a run gave: the spec, the posterior's samples (rows, parameters in the file's order), the fitted
    values (posterior medians), each check pilot's statistics of every target (rows: pilots; columns:
    ``spec.all_targets``; the answer targets re-answered by their folds' response models), the response fit
    (None without Likert targets or features), the files written, wall seconds, and how many simulations this
    run ran (0 for a finished run run again)."""

    spec: CalibrationSpec
    samples: np.ndarray
    fitted: dict[str, float]
    checks: np.ndarray
    responses: Any
    files: tuple[Path, ...]
    wall_s: float
    simulations_run: int


def derived_seed(base: int, *parts: object) -> int:
    """A seed in [0, 2**31) from the file's seed and a label (a round, a simulation's index): stable across
    runs, machines and Python versions (not ``hash``, which is salted per process)."""
    text = "/".join(str(p) for p in (base, *parts))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") % (2**31)


def _run_all(backend: Backend, jobs: Sequence[tuple[Any, tuple[Any, ...]]],
             on_result: Callable[[Any, list[float]], None], on_tick: Callable[[], None]) -> None:
    """Run every (key, args of ``run_simulation``) on ``backend``, at most twice its capacity in flight,
    calling ``on_result(key, statistics)`` as each finishes; any failure cancels the rest and is raised."""
    queue = list(jobs)
    pending: dict[Future[Any], Any] = {}
    try:
        while queue or pending:
            while queue and len(pending) < 2 * max(1, backend.capacity()):
                key, args = queue.pop(0)
                pending[backend.call(run_simulation, *args)] = key
            finished, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            for future in finished:
                key = pending.pop(future)
                on_result(key, list(future.result()))
            on_tick()
    except BaseException:
        for future in pending:
            future.cancel()
        raise


def run_calibration(
    calibration_path: Path | str,
    out_dir: Path | str,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    local_pool: bool = False,
    backend: Backend | None = None,
    progress: Callable[[CalibrationProgress], None] | None = None,
    announce: Callable[[Backend], None] | None = None,
) -> CalibrationResult:
    """Run (or resume) the calibration in ``calibration_path`` into ``out_dir`` (see the module docstring).

    workers, scheduler, local_pool: the backend, as ``vosa-study sweep`` takes them. backend: one made by the
    caller (tests), used instead and left open. progress: called about twice a second. announce(backend): once
    the backend is up. Raises ConfigError / UserError on bad input before anything runs.
    """
    from study.calibration.report import write_report

    started = time.perf_counter()
    out = Path(out_dir)
    spec = load_calibration(calibration_path)
    active: list[Backend] = [] if backend is None else [backend]
    if backend is None and scheduler is not None:
        # Connected first: a scheduler that cannot be reached is refused before the folder is written.
        active.append(make_backend(workers, scheduler, out / LOG_FILE, local_pool))
        if announce is not None:
            announce(active[0])
    try:
        state = CalibrationState.open(out, spec.fingerprint(), spec.source, spec.earlier_fingerprints(),
                                      spec.other_world_fingerprints())
    except BaseException:
        if backend is None and active:
            active[0].close()
        raise
    ran = _RunCount(state, started)

    def on(phase: str, done: int, total: int) -> None:
        if progress is not None:
            progress(CalibrationProgress(phase, done, total))

    def get_backend() -> Backend:
        if not active:
            active.append(make_backend(workers, scheduler, out / LOG_FILE, local_pool))
            if announce is not None:
                announce(active[0])
        return active[0]

    try:
        write_atomic(out / FILE_COPY, spec.path.read_text(encoding="utf-8"))
        fit_targets = spec.population_targets
        mappings = [t.mapping() for t in fit_targets]
        observed = [transformed(t.statistic, t.value) for t in fit_targets]
        n = spec.budget.simulations
        posterior: Posterior | None = None
        for r in range(spec.budget.rounds):
            phase = f"round {r + 1} of {spec.budget.rounds}"
            if not state.round_drawn(r):
                if posterior is None:
                    theta = draw_prior(spec.parameters, n, derived_seed(spec.fit_seed, "draw", r))
                else:
                    theta = posterior.truncated_draws(n, derived_seed(spec.fit_seed, "draw", r))
                state.store_round(r, theta, [derived_seed(spec.fit_seed, "pilot", r, i) for i in range(n)])
            jobs = [(i, (spec.simulator, str(spec.path), _values(spec, theta_i), seed,
                         str(out / SIMULATIONS_DIR / f"r{r + 1}-{i:04d}"), mappings, False))
                    for i, seed, theta_i in state.pending(r)]
            done = [n - len(jobs)]
            on(phase, done[0], n)

            def stored(index: int, stats: list[float], r: int = r, phase: str = phase,
                       done: list[int] = done) -> None:
                state.store_result(r, index, stats)
                done[0] += 1
                ran.stored()
                on(phase, done[0], n)

            if jobs:
                _run_all(get_backend(), jobs, stored, lambda: None)
            theta_all, x_all = state.finished(r)
            x_fit = np.array([[transformed(t.statistic, v) for t, v in zip(fit_targets, row, strict=True)]
                              for row in x_all])
            on(f"training ({phase})", 0, 1)
            posterior = Posterior(spec.parameters, theta_all, x_fit, observed,
                                  derived_seed(spec.fit_seed, "train", r), spec.budget.max_epochs)
            on(f"training ({phase})", 1, 1)
        assert posterior is not None
        with contextlib.suppress(OSError):
            (out / SIMULATIONS_DIR).rmdir()  # each fit simulation's folder went with its result; kept if any is left
        samples = posterior.sample(spec.budget.posterior_samples, derived_seed(spec.fit_seed, "sample"))
        fitted = {p.name: float(np.median(samples[:, j])) for j, p in enumerate(spec.parameters)}

        checks = _check_pilots(spec, state, out, fitted, get_backend, on, ran)
        this_run_s = time.perf_counter() - started
        files = write_report(spec, out, samples, fitted, checks, state.count(spec.budget.rounds)[0], this_run_s,
                             ran.finish(), [fit_targets[j].id for j in posterior.uncovered])
        responses = files.responses
        if files.checks is not None:
            checks = files.checks  # the answer targets on the pilots re-answered out of sample
    finally:
        state.close()
        if backend is None and active:
            active[0].close()
    return CalibrationResult(spec, samples, fitted, checks, responses, files.paths, time.perf_counter() - started,
                             ran.simulations)


def _values(spec: CalibrationSpec, theta: Sequence[float]) -> dict[str, float]:
    return {p.name: float(v) for p, v in zip(spec.parameters, theta, strict=True)}


class _RunCount:
    """What this run has done, kept as it goes: the simulations it ran, and its wall time, added to the
    calibration's total (``CalibrationState.add_wall_s``) with every result it stores, so that a run killed later
    still counts its time up to its last stored result."""

    def __init__(self, state: CalibrationState, started: float) -> None:
        self.state, self.last, self.simulations = state, started, 0

    def stored(self) -> None:
        self.simulations += 1
        self._add()

    def finish(self) -> float:
        """Add the time since the last stored result; the calibration's total wall seconds."""
        return self._add()

    def _add(self) -> float:
        now = time.perf_counter()
        total = self.state.add_wall_s(now - self.last)
        self.last = now
        return total


def check_folder(out: Path, index: int) -> Path:
    """The folder of check pilot ``index`` (0-based): ``DIR/checks/c01`` ..."""
    return out / CHECKS_DIR / f"c{index + 1:02d}"


def _check_pilots(spec: CalibrationSpec, state: CalibrationState, out: Path, fitted: dict[str, float],
                  get_backend: Callable[[], Backend], on: Callable[[str, int, int], None],
                  ran: _RunCount) -> np.ndarray:
    """Every target's statistic (the held-out ones too) on each check pilot, run where not stored yet."""
    targets: Sequence[Target] = spec.all_targets
    mappings = [t.mapping() for t in targets]
    k = spec.budget.check_pilots
    # Checks of another fit (the run has been given more rounds since) are no checks of this one: run anew, in
    # fresh folders (a check pilot's folder left over would resume the other fit's pilot).
    if state.start_checks(spec.budget.rounds, fitted):
        for folder in sorted((out / CHECKS_DIR).glob("c*")):
            shutil.rmtree(folder)
    have = state.checks()
    jobs = [(i, (spec.simulator, str(spec.path), fitted, spec.check_seed + i, str(check_folder(out, i)),
                 mappings, True)) for i in range(k) if i not in have]
    done = [k - len(jobs)]
    on("check pilots", done[0], k)

    def stored(index: int, stats: list[float]) -> None:
        state.store_check(index, spec.check_seed + index, stats)
        done[0] += 1
        ran.stored()
        on("check pilots", done[0], k)

    if jobs:
        _run_all(get_backend(), jobs, stored, lambda: None)
    checks = state.checks()
    return np.array([checks[i] for i in range(k)], dtype=float)


def write_fitted(spec: CalibrationSpec, out: Path, fitted: dict[str, float], samples: np.ndarray,
                 simulations: int, responses: ResponseModel | None = None) -> list[Path]:
    """``posterior.csv`` (one row per sample) and ``fitted.toml``: the medians as a population file
    (``study.population_file``: the pilot simulator's fitted population over its base population file's, or
    the hand-set one, every field written out, with ``responses`` (the response fit's model) or else the base's
    response model as its ``[responses]`` table; ``[source]``: the calibration
    file, the targets fitted and held out, the seeds, the budget, ``simulations`` run in all, the date). A toy
    run's file has the same layout with the toy's fields: it is no population of the simulated participants."""
    from datetime import UTC, datetime

    from study.population_file import population_file_text

    header = ",".join(p.name for p in spec.parameters)
    body = "\n".join(",".join(f"{v:.10g}" for v in row) for row in samples)
    values = {name.split(".", 1)[1]: float(f"{value:.6g}") for name, value in fitted.items()}
    base = spec.simulator.population_file()
    population: Any = values
    if spec.simulator.kind == "pilot":
        from study.simulated import Population

        start = base.population if base is not None else Population()
        population = Population.from_mapping({**asdict(start), **values}, spec.source)
    source: dict[str, Any] = {
        "kind": "calibration", "calibration": spec.source,
        "calibration_sha256": hashlib.sha256(spec.path.read_bytes()).hexdigest(),
        "fitted_targets": len(spec.targets), "held_out_targets": len(spec.held_out),
        "fit_seed": spec.fit_seed, "check_seed": spec.check_seed, "rounds": spec.budget.rounds,
        "simulations": spec.budget.simulations, "simulations_run": simulations,
        "posterior_samples": len(samples), "check_pilots": spec.budget.check_pilots,
        "participants": spec.simulator.participants,
    }
    if spec.simulator.protocol is not None:
        source["protocol"] = display(spec.simulator.protocol)
    if base is not None:
        source["base_population"] = base.name
    source.update(doc="docs/calibration.md", date=datetime.now(UTC).replace(microsecond=0))
    text = population_file_text(
        f"The population fitted by vosa-study calibrate from {spec.source}: the posterior medians of "
        f"{len(samples)} samples\n"
        f"of {spec.budget.rounds} round(s) of {spec.budget.simulations} simulated pilots of "
        f"{spec.simulator.participants} (fit seed {spec.fit_seed}), fitted on {len(spec.targets)} targets; "
        f"{len(spec.held_out)} held out (never fitted).\n"
        + ("" if base is None else f"The free parameters override {base.name}; its other values are kept.\n")
        + f"Fields not free keep {'the base' if base is not None else 'the hand-set'} values. Read by "
        "vosa-study pilot --population FILE and a sweep's population key.",
        source, population,
        responses.to_mapping() if responses is not None else None if base is None else base.responses_table)
    return [write_atomic(out / POSTERIOR_FILE, f"{header}\n{body}\n"), write_atomic(out / FITTED_FILE, text)]
