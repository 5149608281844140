"""What one simulation is: a simulated pilot for a parameter vector and a seed, and the targets' statistics of it.

Both simulators take the free parameters by their dotted names (``population.skill_mean``) and a pilot seed, and
give ``study.calibration.statistics.PilotTables``; ``run_simulation`` (what a worker runs) computes every
target's statistic from them.

* ``pilot``: ``run_pilot_simulation``, the real simulated participants. The parameters become a sweep cell of one
  combination (``study.sweeps.cells.plan_cells``: the base protocol, its scenes and the population with the
  parameters' values over the base population file's, validated by the real loaders), written into the
  simulation's folder as a sweep writes a cell (``materialise``) and run as a pilot (``study.pilot.prepare_pilot``
  and ``run_participant`` for each participant, in this process: the simulation is the unit a worker runs). The
  statistics are read from its database. A simulation killed mid-way resumes in its database like any pilot.
* ``toy``: ``ToySimulator``, a stand-in whose parameters have a known effect on the same statistics (a lognormal
  person effect on time, assistance saving a share of it, failures with a known rate), in milliseconds: the
  parameter-recovery tests and a quick try of the command use it. Its tables have no Likert items.
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from study.calibration.spec import SimulatorSpec
from study.calibration.statistics import PilotTables, compute_all
from study.errors import UserError

DB_FILE = "pilot.db"
LOCK_RETRIES = 30
LOCK_RETRY_S = 2.0


@dataclass(frozen=True)
class ToyPopulation:
    """The stand-in's population. time_median_s: s, the median Teleop time in pick and place (shelving takes
    ``SHELVING_FACTOR`` times as long). time_log_sd: the SD of a person's log-time effect (between-person
    spread). assist_gain: the share of Teleop's time SAG saves (VOSA saves 95 % of that). failure_rate: the
    chance that an attempt fails (re-attempted up to 3 times)."""

    time_median_s: float = 60.0
    time_log_sd: float = 0.2
    assist_gain: float = 0.2
    failure_rate: float = 0.05


TOY_TASKS: tuple[str, ...] = ("pick_and_place", "shelving")
TOY_TREATMENTS: tuple[str, ...] = ("teleop", "sag", "vosa")
TOY_MEASURES: tuple[str, ...] = ("time_s", "input_magnitude")
SHELVING_FACTOR = 2.5
WITHIN_LOG_SD = 0.1  # a person's attempt-to-attempt variation of log time
TOY_RANGES: dict[str, tuple[float, float]] = {
    "population.time_median_s": (0.0, math.inf), "population.time_log_sd": (0.0, 5.0),
    "population.assist_gain": (0.0, 1.0), "population.failure_rate": (0.0, 1.0),
}


class ToySimulator:
    """The stand-in simulated pilot (see the module docstring): ``participants`` people each doing both toy
    tasks under every treatment."""

    def __init__(self, participants: int, delay_s: float = 0.0) -> None:
        self.participants, self.delay_s = participants, delay_s

    def tables(self, values: Mapping[str, float], seed: int) -> PilotTables:
        """The pilot's tables under the population ``values`` (dotted names) with people seeded by ``seed``."""
        pop = ToyPopulation(**{name.split(".", 1)[1]: float(v) for name, v in values.items()})
        rng = np.random.default_rng(seed)
        person = rng.standard_normal(self.participants)
        factor = {"teleop": 1.0, "sag": 1.0 - pop.assist_gain, "vosa": 1.0 - 0.95 * pop.assist_gain}
        effort = {"teleop": 3.0, "sag": 1.5, "vosa": 1.6}
        rows, failed, prefs = [], [], []
        for i in range(self.participants):
            code = f"P{i + 1:02d}"
            for task in TOY_TASKS:
                scale = 1.0 if task == "pick_and_place" else SHELVING_FACTOR
                times = {}
                for treatment in TOY_TREATMENTS:
                    t = pop.time_median_s * scale * factor[treatment] * math.exp(
                        pop.time_log_sd * person[i] + WITHIN_LOG_SD * rng.standard_normal())
                    times[treatment] = t
                    rows.append((code, task, treatment, "time_s", t))
                    rows.append((code, task, treatment, "input_magnitude",
                                 t * effort[treatment] * math.exp(0.1 * rng.standard_normal())))
                    for _ in range(3):
                        if rng.random() >= pop.failure_rate:
                            break
                        failed.append((code, task, treatment))
                prefs.append((code, task, min(times, key=lambda k: times[k])))
        if self.delay_s > 0:
            time.sleep(self.delay_s)
        return PilotTables(
            pd.DataFrame(rows, columns=["participant", "task", "treatment", "measure", "value"]),
            pd.DataFrame(failed, columns=["participant", "task", "treatment"]),
            pd.DataFrame(prefs, columns=["participant", "task", "preference"]),
            (), frozenset(TOY_MEASURES),
        )


def population_ranges() -> dict[str, tuple[float, float]]:
    """{``population.<field>``: (low, high)} of the real operator population's fields (the open range a prior's
    bounds must lie in)."""
    from study.simulated.population import Population  # the one import of the simulated participant here

    out = {}
    for f in fields(Population):
        low, high, _, _ = Population.field_range(f.name)
        out[f"population.{f.name}"] = (low, high)
    return out


def simulator_names(spec: SimulatorSpec, source: str) -> tuple[dict[str, tuple[str, ...]], dict[str, tuple[float,
                                                                                                              float]]]:
    """({"tasks", "treatments", "measures", "likert": names}, {parameter: its range}) of a simulator: what a
    calibration file's targets and parameters may name. ConfigError when the pilot's protocol is wrong."""
    if spec.kind == "toy":
        return ({"tasks": TOY_TASKS, "treatments": TOY_TREATMENTS, "measures": TOY_MEASURES, "likert": ()},
                dict(TOY_RANGES))
    from analysis.measures import OBJECTIVE_MEASURES
    from study.protocol import load_protocol

    assert spec.protocol is not None
    protocol = load_protocol(spec.protocol)
    items = tuple(item.id for item in protocol.questionnaire.items)
    names = {"tasks": protocol.task_names, "treatments": protocol.treatment_names,
             "measures": tuple(m.key for m in OBJECTIVE_MEASURES) + items, "likert": items}
    return names, population_ranges()


def run_pilot_simulation(spec: SimulatorSpec, calibration_path: Path, values: Mapping[str, float], seed: int,
                         folder: Path) -> Path:
    """Run (or resume) the simulated pilot of ``values`` (dotted population names) and ``seed`` in ``folder``,
    exactly as a sweep cell of those values runs (see the module docstring); the database's path."""
    from study.pilot import prepare_pilot, run_participant
    from study.sweeps.cells import materialise, plan_cells
    from study.sweeps.spec import Factor, SweepSpec
    from study.worlds.sim_settings import preset

    assert spec.protocol is not None
    base = spec.population_file()
    sweep = SweepSpec(path=calibration_path, protocol_path=spec.protocol, participants=spec.participants, seed=seed,
                      factors=tuple(Factor(name, (float(v),)) for name, v in values.items()), heatmap=None,
                      population_file=base)
    (cell,) = plan_cells(sweep)
    protocol = materialise(cell, folder, sweep)
    db = folder / DB_FILE
    codes = prepare_pilot(db, protocol, spec.participants, seed, cell.population, base,
                          world=preset(spec.world_settings))
    for code in codes:
        for _ in range(LOCK_RETRIES):
            _, end, done, total = run_participant(str(db), code, seed)
            if end != "locked":
                break
            time.sleep(LOCK_RETRY_S)  # the process of a run killed a moment ago is still finishing
        if done < total:
            raise UserError(f"{db}: {code}'s simulated session ended {end} after {done} of {total} steps")
    return db


def run_simulation(spec: SimulatorSpec, calibration_path: str, values: Mapping[str, float], seed: int,
                   folder: str, targets: Sequence[Mapping[str, Any]], keep: bool) -> list[float]:
    """One simulation on a worker: the pilot (or the toy) of ``values`` and ``seed``, then each target's
    statistic (``targets``: their mappings, in order). The pilot's folder is removed afterwards unless ``keep``
    (a simulated pilot of 18 stores tens of MB of trajectories)."""
    if spec.kind == "toy":
        return compute_all(targets, ToySimulator(spec.participants, spec.delay_s).tables(values, seed))
    path = Path(folder)
    db = run_pilot_simulation(spec, Path(calibration_path), values, seed, path)
    stats = compute_all(targets, PilotTables.from_database(db))
    if not keep:
        shutil.rmtree(path, ignore_errors=True)
    return stats
