"""The population file: a simulated population as data (``protocols/populations/*.toml``).

A population file is TOML: a header comment block saying in words what the population is and where it came
from, then three tables::

    # The paper's population, fitted by vosa-study calibrate ...

    [source]                               # where the values came from
    kind = "calibration"                   # "calibration" (written by vosa-study calibrate) or "hand-set"
    calibration = "protocols/calibrations/paper.toml"   # calibration: the calibration file the run read
    calibration_sha256 = "..."             # calibration: its SHA-256
    fitted_targets = 33                    # calibration: how many targets were fitted
    held_out_targets = 25                  # calibration: how many were held out (never fitted)
    fit_seed = 0                           # calibration: the seeds, the budget and the pilots' size
    check_seed = 1000
    rounds = 2
    simulations = 16                       # simulated pilots per round
    simulations_run = 32                   # in all
    posterior_samples = 2000
    check_pilots = 10
    participants = 18                      # per simulated pilot
    protocol = "protocols/paper.toml"      # the protocol the simulated pilots ran
    base_population = "..."                # optional: the population file the free parameters overrode
    doc = "docs/calibration.md"            # the document that says how (hand-set: the one that says why)
    date = 2026-12-24T03:00:00Z            # when it was written (optional for a hand-set file)

    [population]                           # study.simulated.Population's fields (every one, written out)
    reaction_median_s = 0.30
    ...

    [responses]                            # optional: the questionnaire response model
    ...

A hand-set file's ``[source]`` has ``kind = "hand-set"``, ``doc`` and optionally ``date``. ``[population]`` is
checked by ``Population.from_mapping`` (a missing field takes ``Population()``'s default, but the shipped files
write every field out, so they do not change when a default does). ``[responses]`` is the response model's
table: kept as read (``responses_table``: what a pilot stores, a sweep cell hashes and a calibration writes
on) and read by ``response_model``, the one place that turns it into the model (``responses``). Every mistake
(a missing file, a folder, unreadable or invalid TOML, an unknown table or key, a wrong type) is one
``ConfigError`` naming the file and the key, before anything runs.

``population_file_text`` writes the format (``vosa-study calibrate``'s ``fitted.toml``).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import tomli_w

from study.config_file import REQUIRED, ConfigTable, parse_toml, read_toml
from study.errors import ConfigError
from study.responses import ResponseModel
from study.simulated import Population
from study.storage.values import display_path

SOURCE_KINDS: tuple[str, ...] = ("calibration", "hand-set")
# The [source] keys of a calibration's file beside kind, doc and date: (name, "integer" | "string", required).
CALIBRATION_KEYS: tuple[tuple[str, str, bool], ...] = (
    ("calibration", "string", True), ("calibration_sha256", "string", True),
    ("fitted_targets", "integer", True), ("held_out_targets", "integer", True),
    ("fit_seed", "integer", True), ("check_seed", "integer", True), ("rounds", "integer", True),
    ("simulations", "integer", True), ("simulations_run", "integer", True),
    ("posterior_samples", "integer", True), ("check_pilots", "integer", True),
    ("participants", "integer", True), ("protocol", "string", False), ("base_population", "string", False),
)

@dataclass(frozen=True)
class PopulationFile:
    """A validated population file. path: the file (absolute). sha256: of its bytes (hex). population: the
    ``[population]`` table over ``Population()``'s defaults. responses_table: the ``[responses]`` table as read
    (plain values; None when the file has none: the hand-set response model), responses: the model it gives
    (``response_model``). source: the ``[source]`` table (dates as ISO text)."""

    path: Path
    sha256: str
    population: Population
    responses_table: Mapping[str, Any] | None
    responses: ResponseModel | None
    source: Mapping[str, Any]

    @property
    def name(self) -> str:
        """The file as errors and records name it: relative to the working folder when inside it."""
        return display_path(self.path)

    def record(self) -> dict[str, Any]:
        """What a pilot stores of the file beside its population (JSON): the path, the SHA-256, the source."""
        return {"path": self.name, "sha256": self.sha256, "source": dict(self.source)}


def plain_table(values: Mapping[str, Any], source: str, key: str = "responses") -> dict[str, Any]:
    """``values`` (the table ``key`` of file ``source``) as a dict of numbers, strings, booleans, lists and
    tables, what JSON stores with a pilot; ConfigError naming the key of anything else (a date, a NaN)."""
    def check(value: Any, at: str) -> Any:
        if isinstance(value, Mapping):
            return {str(k): check(v, f"{at}.{k}") for k, v in value.items()}
        if isinstance(value, list):
            return [check(v, f"{at}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(source, at, "a finite number", value)
        if isinstance(value, str | int | float | bool):
            return value
        raise ConfigError(source, at, "a number, a string, true / false, a list or a table", value)

    return {str(k): check(v, f"{key}.{k}") for k, v in values.items()}


def response_model(table: Mapping[str, Any], source: str) -> ResponseModel:
    """The response model of a ``[responses]`` table (a ``plain_table``; file ``source``): the one place that
    reads it (a ConfigError naming the file and key on a bad table)."""
    return ResponseModel.from_mapping(table, source)


def _source(table: ConfigTable) -> dict[str, Any]:
    kind = table.string("kind", choices=SOURCE_KINDS)
    out: dict[str, Any] = {"kind": kind, "doc": table.string("doc")}
    date = table.raw("date", REQUIRED if kind == "calibration" else None,
                     "a TOML date or date-time (2026-12-24T03:00:00Z)")
    if date is not None:
        if not isinstance(date, dt.date | dt.datetime):
            raise table.error("date", "a TOML date or date-time (2026-12-24T03:00:00Z), not a string", date)
        out["date"] = date.isoformat()
    if kind == "calibration":
        for name, what, required in CALIBRATION_KEYS:
            if what == "integer":
                if required or table.has(name):
                    out[name] = table.integer(name, low=0)
            elif required or table.has(name):
                out[name] = table.string(name)
    else:
        for name, _, _ in CALIBRATION_KEYS:
            table.refuse(name, 'a key of a calibration\'s [source] only (kind = "calibration")')
    table.done()
    return out


def load_population_file(path: Path | str, file: str | None = None) -> PopulationFile:
    """Read and check the population file at ``path`` (see the module docstring), named ``file`` in errors
    (default: the path as given). ConfigError on any mistake."""
    path = Path(path)
    name = file if file is not None else str(path)
    text = read_toml(path, name, "population TOML")
    top = ConfigTable(name, parse_toml(text, name))
    source = _source(top.table("source"))
    table = top.table("population")
    population = Population.from_mapping(table.data, name)
    table.used.update(table.data)
    responses_table = plain_table(top.table("responses").data, name) if top.has("responses") else None
    responses = None if responses_table is None else response_model(responses_table, name)
    top.done()
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
    return PopulationFile(path.resolve(), digest, population, responses_table, responses, source)


def population_file_text(header: str, source: Mapping[str, Any], population: Population | Mapping[str, float],
                         responses: Mapping[str, Any] | None = None) -> str:
    """A population file: ``header`` (lines, each written as a comment), then ``[source]``, every field of
    ``population`` (a mapping: those fields only) and, when given, ``[responses]``; ``load_population_file``
    reads it back to the same population."""
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    fields = asdict(population) if isinstance(population, Population) else dict(population)
    body: dict[str, Any] = {"source": dict(source), "population": fields}
    if responses is not None:
        body["responses"] = dict(responses)
    return f"{comment}\n{tomli_w.dumps(body)}"


__all__ = [
    "PopulationFile",
    "load_population_file",
    "plain_table",
    "population_file_text",
    "response_model",
]
