"""The calibration file: what to simulate, what to fit it to, which parameters are free, the budget, the seeds.

A calibration file is TOML (``protocols/calibrations/paper.toml`` is the paper's)::

    title = "The paper's 18 participants"

    [simulator]
    kind = "pilot"                      # "pilot": study.pilot's sessions; "toy": the cheap stand-in (tests)
    protocol = "../paper.toml"          # pilot only: the protocol each simulated pilot runs, relative to this file
    population = "../populations/hand-set.toml"   # pilot only, optional: the base population file (relative to
                                        # this file) whose values the free parameters override; default the
                                        # hand-set Population()
    participants = 18                   # simulated participants in each simulated pilot
    world_settings = "full"             # pilot only, optional: the world's settings preset (study.worlds.sim_settings)
                                        # every simulated pilot runs in, whatever a worker's environment says

    [parameters."population.skill_mean"]   # a free parameter: a population field by its dotted name
    low = 0.4                           # its prior: uniform on [low, high], inside the field's allowed range
    high = 0.9

    [targets.pp_time_f]                 # a fit target, by its id
    statistic = "between_f"             # a kind of study.calibration.statistics.STATISTICS
    task = "pick_and_place"             # the keys that kind needs (task, treatment, reference, measure, ...)
    measure = "time_s"
    value = 5.14                        # the paper's value
    se = 0.5                            # optional: its standard error where the paper gives one
    source = "Sec. VI-A, H1"            # optional: where the paper says it

    [held_out.dg_time_f]                # a held-out target: never fitted, computed once for the report
    statistic = "between_f"
    ...

    [budget]
    rounds = 2                          # rounds of sequential (truncated) neural posterior estimation
    simulations = 40                    # simulated pilots per round
    posterior_samples = 2000            # drawn from the final posterior
    check_pilots = 10                   # pilots at the fitted parameters, different seeds, for the report
    max_epochs = 300                    # training epochs at most per round

    [seeds]
    fit = 0                             # parameter draws, simulated pilots' seeds, the network's training
    check = 1000                        # the check pilots' seeds: check, check + 1, ...

    [response_fit]
    folds = 2                           # the report's cross-fitting: check pilot i is in fold i mod folds and
                                        # is re-answered by a response model fitted on the other folds' pilots
                                        # (2 to check_pilots; not in the fingerprint: it decides only the report)
    prior_sd = 1.0                      # probit units: the SD of the response fit's normal prior on each weight
                                        # and cut point around the hand-set model's (> 0 and <= 10; not in the
                                        # fingerprint either)

Every key is checked before anything runs; a mistake is one ``ConfigError`` line naming the file and the key,
with "did you mean" for a misspelt key, statistic, task, treatment or measure. A target that depends on the
answers (``ANSWER_STATISTICS``, or any statistic of a Likert item) is an answer target: the response-model fit
(``study.calibration.responses``) fits the Likert cell means, and every answer target is computed on the check
pilots re-answered with the fitted model. Every other fit target is a behaviour target, the only ones the
population's fit (``study.calibration.inference``) uses.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from study.calibration.statistics import STATISTICS
from study.config_file import NAME, NAME_EXPECTED, ConfigTable, parse_toml, read_toml
from study.errors import ConfigError
from study.population_file import PopulationFile, load_population_file
from study.simulated.population import population_identity
from study.worlds.sim_settings import PRESETS, settings_values

SIMULATOR_KINDS: tuple[str, ...] = ("pilot", "toy")
TARGET_TABLES: tuple[str, ...] = ("targets", "held_out")
# Keys of a target that name a task, a treatment or a measure (checked against the simulator's names).
NAME_KEYS: dict[str, str] = {"task": "tasks", "treatment": "treatments", "reference": "treatments",
                             "preferred": "treatments", "measure": "measures"}
MAX_SIMULATIONS = 100_000
MAX_PRIOR_SD = 10.0  # probit units: wider is no prior at all for a 7-point scale (its 6 cut points span about 6)
# Statistics of the answers whatever their measure: the items' tests and the preferences (chosen from answers).
ANSWER_STATISTICS: tuple[str, ...] = ("significant_items", "preference_share", "always_preferred_mean")


@dataclass(frozen=True)
class Parameter:
    """A free parameter: its dotted name (``population.skill_mean``) and its uniform prior's bounds."""

    name: str
    low: float
    high: float

    @property
    def field(self) -> str:
        """The population field (the name without ``population.``)."""
        return self.name.split(".", 1)[1]


@dataclass(frozen=True)
class Target:
    """A statistic the simulated pilots are compared with: its id, the statistic's kind and keys (task,
    treatment, ...), the paper's value, its standard error (None where the paper gives none), where the paper
    says it, and whether it is held out (never fitted). ``fitted_by``: "population" (the population's fit: a
    behaviour target), "responses" (an answer target: the response-model fit) or "held_out". ``answers``: the
    statistic depends on the questionnaire answers (computed on pilots re-answered with the fitted model)."""

    id: str
    statistic: str
    keys: Mapping[str, Any]
    value: float
    se: float | None
    source: str
    held_out: bool
    fitted_by: str = "population"
    answers: bool = False

    def mapping(self) -> dict[str, Any]:
        """The statistic and its keys, as ``study.calibration.statistics.compute`` takes them."""
        return {"statistic": self.statistic, **self.keys}

    def describe(self) -> str:
        """The statistic in words: "between-subjects F of time_s in pick_and_place"."""
        return STATISTICS[self.statistic].describe.format(**{k: str(v) for k, v in self.keys.items()})


@dataclass(frozen=True)
class SimulatorSpec:
    """Which simulator: its kind, its protocol (pilot only; absolute), participants per pilot, for the toy
    its pause per simulation (s: a test's way to kill a run mid-way), and for the pilot its base population
    file (absolute; None: the hand-set population) and the name of its world settings preset (``FULL``, the
    world the calibrations before the key ran in, by default)."""

    kind: str
    participants: int
    protocol: Path | None = None
    delay_s: float = 0.0
    population: Path | None = None
    world_settings: str = "full"

    def population_file(self) -> PopulationFile | None:
        """The base population file, read (None without one)."""
        return None if self.population is None else load_population_file(self.population, display(self.population))


# The budget's keys a finished run may be given more of (or less): out of the fingerprint (``fingerprint``).
EXTENSIBLE_BUDGET = ("rounds", "check_pilots")


@dataclass(frozen=True)
class Budget:
    """How much to simulate: rounds of NPE, simulated pilots per round, posterior samples, check pilots, and
    training epochs at most per round."""

    rounds: int
    simulations: int
    posterior_samples: int
    check_pilots: int
    max_epochs: int


@dataclass(frozen=True)
class CalibrationSpec:
    """A validated calibration file (see the module docstring). path: the file (absolute)."""

    path: Path
    title: str
    simulator: SimulatorSpec
    parameters: tuple[Parameter, ...]
    targets: tuple[Target, ...]
    held_out: tuple[Target, ...]
    budget: Budget
    fit_seed: int
    check_seed: int
    likert: tuple[str, ...] = field(default_factory=tuple)
    response_folds: int = 2
    response_prior_sd: float = 1.0

    @property
    def source(self) -> str:
        """The file as errors name it."""
        return display(self.path)

    @property
    def population_targets(self) -> tuple[Target, ...]:
        """The fit targets the population's fit uses: the behaviour targets (time, input, failures, mode
        switching), none that depends on the answers."""
        return tuple(t for t in self.targets if t.fitted_by == "population")

    @property
    def response_targets(self) -> tuple[Target, ...]:
        """The answer targets among the fit targets (never a held-out one): the Likert cell means the response
        fit fits, and the items' tests and preferences computed from the answers."""
        return tuple(t for t in self.targets if t.fitted_by == "responses")

    @property
    def all_targets(self) -> tuple[Target, ...]:
        return self.targets + self.held_out

    def fingerprint(self) -> str:
        """A hash of everything that decides each stored result, a round's draws and simulations (not the file's
        comments or layout): a run folder holds one calibration, and a different one into it is refused. The
        protocol is named by its path from the calibration file's folder, so a checkout moved or copied elsewhere
        (the same files) keeps the fingerprint. ``response_folds`` and ``response_prior_sd`` are left out: they
        decide only the report, which every run writes anew from the stored check pilots (a folder from before
        the keys resumes; other values rewrite the report). So are the budget's ``rounds`` and ``check_pilots``:
        round r's draws depend only on the rounds before it, so a finished run given more rounds (or check
        pilots) resumes, keeps every stored simulation and runs only the new ones; its check pilots are run again
        when the fit they were made at changed (``CalibrationState.checks_made_for``). A world settings preset
        other than FULL (the world of c397e18, which does not change) enters with its values, so that a folder
        whose simulations ran in a preset's earlier values is not resumed in its present ones."""
        return self._fingerprint(self._relative_protocol())

    def _relative_protocol(self) -> str | None:
        return None if self.simulator.protocol is None else os.path.relpath(self.simulator.protocol,
                                                                            self.path.parent)

    def earlier_fingerprints(self) -> tuple[str, ...]:
        """Fingerprints this calibration had in earlier versions of the code, which ``CalibrationState.open``
        accepts (and replaces by ``fingerprint()``): the protocol named by its absolute path (a folder that only
        the checkout it was made in could resume), and with the whole budget in the hash (before a run could be
        given more rounds)."""
        relative, absolute = self._relative_protocol(), str(self.simulator.protocol)
        return (self._fingerprint(absolute), self._fingerprint(relative, whole_budget=True),
                self._fingerprint(absolute, whole_budget=True))

    def other_world_fingerprints(self) -> dict[str, str]:
        """Fingerprints this calibration had before its world settings preset's values were part of the hash
        (each of ``fingerprint`` and ``earlier_fingerprints``'s kinds), with why a folder under one is refused:
        its simulations ran in the preset's values of then, which FAST's since issue 20's sixth pass are not.
        Empty in FULL, whose fingerprint never held the values."""
        if self.simulator.world_settings == "full":
            return {}
        relative, absolute = self._relative_protocol(), str(self.simulator.protocol)
        why = (f"its simulations ran in the {self.simulator.world_settings!r} world settings as they were before "
               "the preset's values were part of the run (FAST changed since: docs/pilot-findings.md, \"Throughput "
               "and the world settings\"); use a new folder, or the code it was made with")
        return {self._fingerprint(protocol, whole_budget, world_values=False): why
                for protocol in (relative, absolute) for whole_budget in (False, True)}

    def _fingerprint(self, protocol: str | None, whole_budget: bool = False, world_values: bool = True) -> str:
        simulator = asdict(self.simulator)
        del simulator["population"]  # a run without a base population file keeps the fingerprint it had
        if simulator["world_settings"] == "full":  # a run from before the key (it ran in FULL) keeps its fingerprint
            del simulator["world_settings"]
        budget = {k: v for k, v in asdict(self.budget).items() if whole_budget or k not in EXTENSIBLE_BUDGET}
        content = {"simulator": {**simulator, "protocol": str(protocol)},
                   "parameters": [asdict(p) for p in self.parameters],
                   "targets": [{**asdict(t), "keys": dict(t.keys)} for t in self.all_targets],
                   "budget": budget, "seeds": [self.fit_seed, self.check_seed]}
        if world_values and "world_settings" in simulator:
            content["world"] = settings_values(PRESETS[simulator["world_settings"]])
        if self.simulator.protocol is not None:
            content["protocol_text"] = self.simulator.protocol.read_text(encoding="utf-8")
        base = self.simulator.population_file()
        if base is not None:  # its values, not its comments or its path
            content["population"] = {"population": population_identity(base.population),
                                     "responses": base.responses_table}
        return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()


def display(path: Path) -> str:
    """A path as errors name it: relative to the working folder when inside it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _choice(table: ConfigTable, name: str, known: Sequence[str], what: str) -> str:
    """A string that must be one of ``known``; a near miss gets "did you mean"."""
    value = table.string(name)
    if value not in known:
        near = difflib.get_close_matches(value, list(known), n=1, cutoff=0.6)
        hint = f"did you mean {near[0]}? " if near else ""
        raise table.error(name, f"{what} ({hint}one of {', '.join(known)})", value)
    return value


def _simulator(top: ConfigTable, path: Path) -> SimulatorSpec:
    table = top.table("simulator")
    kind = _choice(table, "kind", SIMULATOR_KINDS, "a simulator kind")
    participants = table.integer("participants", low=2, high=10_000)
    protocol = population = None
    delay = 0.0
    world = "full"
    if kind == "pilot":
        rel = table.string("protocol")
        protocol = (path.parent / rel).resolve()
        if not protocol.is_file():
            raise table.error("protocol", f"an existing protocol file; no file at {protocol}", rel)
        table.refuse("delay_s", "a key of the toy simulator only")
        if table.raw("population", None) is not None:  # read even when absent: a misspelt key gets "did you mean"
            rel = table.string("population")
            population = (path.parent / rel).resolve()
            if not population.is_file():
                raise table.error("population", f"an existing population file; no file at {population}", rel)
        if table.raw("world_settings", None) is not None:
            world = _choice(table, "world_settings", sorted(PRESETS), "a world settings preset")
    else:
        table.refuse("world_settings", "a key of the pilot simulator only (the toy has no world)")
        table.refuse("protocol", "a key of the pilot simulator only (the toy simulates no protocol)")
        table.refuse("population", "a key of the pilot simulator only (the toy has its own population)")
        delay = table.number("delay_s", 0.0, low=0.0, high=60.0)
    table.done()
    spec = SimulatorSpec(kind, participants, protocol, delay, population, world)
    spec.population_file()  # a mistake in it is refused now, naming that file and its key
    return spec


def _parameters(top: ConfigTable, ranges: Mapping[str, tuple[float, float]]) -> tuple[Parameter, ...]:
    outer = top.table("parameters")
    params = []
    known = list(ranges)
    for name in outer.data:
        key = outer.key(name)
        if name not in ranges:
            near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]}? " if near else ""
            raise ConfigError(outer.file, key, f"a free parameter of the simulator ({hint}one of "
                                               f"{', '.join(known)})", name)
        table = outer.table(name)
        lowest, highest = ranges[name]
        low = table.number("low", expected=f"a number inside {name}'s range ({lowest:g}, {highest:g})")
        high = table.number("high", expected=f"a number inside {name}'s range ({lowest:g}, {highest:g})")
        for which, v in (("low", low), ("high", high)):
            if not lowest < v < highest:
                raise table.error(which, f"a number inside {name}'s range ({lowest:g}, {highest:g})", v)
        if not high > low:
            raise table.error("high", f"a number above low ({low:g})", high)
        table.string("prior", "uniform", choices=("uniform",))
        table.done()
        params.append(Parameter(name, low, high))
    if not params:
        raise outer.error("(table)", "at least one free parameter ([parameters.\"population.<field>\"])")
    return tuple(params)


def _targets(top: ConfigTable, table_name: str, names: Mapping[str, Sequence[str]],
             likert: Sequence[str]) -> list[Target]:
    held_out = table_name == "held_out"
    out = []
    for target_id, table in top.named_tables(table_name, required=not held_out):
        statistic = _choice(table, "statistic", list(STATISTICS), "a statistic")
        kind = STATISTICS[statistic]
        keys: dict[str, Any] = {}
        for key in kind.needs:
            known = names[NAME_KEYS[key]]
            keys[key] = _choice(table, key, known, f"a {NAME_KEYS[key][:-1]} of the simulator")
        for key, default in kind.optional.items():
            keys[key] = table.number(key, default, low=0.0, high=1.0, low_open=True)
        if "reference" in keys and keys["reference"] == keys["treatment"]:
            raise table.error("reference", f"a treatment other than {keys['treatment']}", keys["reference"])
        value = table.number("value")
        se_raw = table.raw("se", None)
        se = None if se_raw is None else table.number("se", low=0.0, low_open=True)
        source = table.text("source")
        for other in ("task", "treatment", "reference", "measure", "preferred", "alpha"):
            if other not in keys:
                table.refuse(other, f"no key of the statistic {statistic} (it takes {', '.join(keys)})")
        table.done()
        answers = statistic in ANSWER_STATISTICS or keys.get("measure") in likert
        out.append(Target(target_id, statistic, keys, value, se, source, held_out,
                          "held_out" if held_out else "responses" if answers else "population", answers))
    if not held_out and not out:
        raise top.error(table_name, "at least one fit target ([targets.<id>])")
    return out


def _budget(top: ConfigTable) -> Budget:
    table = top.table("budget")
    budget = Budget(
        rounds=table.integer("rounds", 1, low=1, high=20),
        simulations=table.integer("simulations", low=2, high=MAX_SIMULATIONS),
        posterior_samples=table.integer("posterior_samples", 2000, low=100, high=1_000_000),
        check_pilots=table.integer("check_pilots", 10, low=2, high=1000),
        max_epochs=table.integer("max_epochs", 300, low=1, high=100_000),
    )
    table.done()
    return budget


def load_calibration(path: Path | str) -> CalibrationSpec:
    """Read and check the calibration file at ``path`` (see the module docstring); ConfigError on any mistake,
    before anything runs."""
    from study.calibration.simulators import simulator_names

    path = Path(path).resolve()
    source = display(path)
    top = ConfigTable(source, parse_toml(read_toml(path, source, "calibration TOML"), source))
    title = top.text("title")
    simulator = _simulator(top, path)
    names, ranges = simulator_names(simulator, source)
    parameters = _parameters(top, ranges)
    likert = tuple(names["likert"])
    targets = _targets(top, "targets", names, likert)
    held = _targets(top, "held_out", names, likert)
    ids = [t.id for t in targets]
    for t in held:
        if t.id in ids:
            raise ConfigError(source, f"held_out.{t.id}", "an id not used by a fit target", t.id)
    for t in (*targets, *held):
        if not NAME.fullmatch(t.id):
            raise ConfigError(source, f"targets.{t.id}", NAME_EXPECTED, t.id)
    budget = _budget(top)
    seeds = top.table("seeds", required=False)
    fit_seed = seeds.integer("fit", 0, low=0, high=2**31 - 1)
    check_seed = seeds.integer("check", 1000, low=0, high=2**31 - 1)
    seeds.done()
    folds, prior_sd = _response_fit(top, budget)
    top.done()
    if check_seed <= fit_seed < check_seed + budget.check_pilots:
        raise seeds.error("check", f"seeds that do not include the fit seed {fit_seed}", check_seed)
    return CalibrationSpec(path, title, simulator, parameters, tuple(targets), tuple(held), budget, fit_seed,
                           check_seed, likert, folds, prior_sd)


def _response_fit(top: ConfigTable, budget: Budget) -> tuple[int, float]:
    """``[response_fit]``: ``folds``, 2 to ``check_pilots`` (every fold holds a pilot to re-answer, and every
    fold's model is fitted on at least one other), and ``prior_sd``, > 0 and <= MAX_PRIOR_SD probit units."""
    table = top.table("response_fit", required=False)
    expected = f"an integer from 2 to check_pilots ({budget.check_pilots}): folds of the check pilots"
    value = table.raw("folds", 2, expected)
    if isinstance(value, bool) or not isinstance(value, int) or not 2 <= value <= budget.check_pilots:
        raise table.error("folds", expected, value)
    expected_sd = f"a number > 0 and <= {MAX_PRIOR_SD:g}: probit units of the response fit's prior"
    prior_sd = table.raw("prior_sd", 1.0, expected_sd)
    if (isinstance(prior_sd, bool) or not isinstance(prior_sd, int | float) or not math.isfinite(prior_sd)
            or not 0.0 < prior_sd <= MAX_PRIOR_SD):
        raise table.error("prior_sd", expected_sd, prior_sd)
    table.done()
    return value, float(prior_sd)
