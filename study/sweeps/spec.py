"""The sweep file: which protocol, how many participants a cell, the seed, and the grid of factors.

A sweep file is TOML (``protocols/sweeps/*.toml`` are examples)::

    protocol = "../pilot-short.toml"     # the base protocol, relative to this file
    population = "../populations/paper.toml"   # optional: the base population file, relative to this file
    participants = 6                     # simulated participants in every cell
    seed = 0                             # the pilot seed of every cell: the same people in every cell

    [factors]                            # each factor's values; the grid is every combination
    "population.skill_mean" = [0.45, 0.625, 0.8]          # a field of study.simulated.Population
    "assistance.alpha_max" = [0.6, 0.8]                   # a key of the protocol's [assistance] table
    "counter.kind" = ["geometric"]                        # a key of the protocol's [counter] table
    "scene.pick_and_place.soup_can.dx" = [0.0, 0.03]      # m: shift an object (or fixture) of a task's scene

    [report]
    heatmap = ["population.skill_mean", "assistance.alpha_max"]   # two factors: a heat map per hypothesis

Without ``population`` a cell's population is ``Population()`` (the hand-set one) with its ``population.*``
factors; with it, the file's population (``study.population_file``) with the factors overriding its values, and
the file's response model. Factors may also be written as nested tables (``[factors.population] skill_mean =
[...]``). Here each value is checked for its type and, for the population, its range; whether an assistance,
counter or scene value is acceptable is for the protocol and scene loaders to say, on every cell's derived files
(``study.sweeps.cells``), before anything runs. Every mistake is a ``ConfigError`` naming this file and the key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from study.config_file import ConfigTable, parse_toml, read_toml
from study.errors import ConfigError
from study.population_file import PopulationFile, load_population_file
from study.simulated import Population

FACTOR_KINDS: tuple[str, ...] = ("population", "assistance", "counter", "scene")
SCENE_SHIFTS: tuple[str, ...] = ("dx", "dy")
MAX_SHIFT_M = 0.5
# Each cell is a pilot planned, written and validated before any runs: 1000 cells is already days of sessions,
# more is a typo in a factor's list (a planning pass over 10,000 cells alone writes tens of thousands of files).
MAX_CELLS = 1000


@dataclass(frozen=True)
class Factor:
    """One axis of the grid: its dotted name (``population.skill_mean``, ``assistance.alpha_max``,
    ``scene.<task>.<object>.dx``) and its values in the file's order."""

    name: str
    values: tuple[Any, ...]

    @property
    def kind(self) -> str:
        """The kind: population, assistance, counter or scene."""
        return self.name.split(".", 1)[0]

    @property
    def key(self) -> str:
        """The name without its kind: the population field, the protocol key, or ``<task>.<object>.<dx|dy>``."""
        return self.name.split(".", 1)[1]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file. path: the file (absolute). protocol_path: the base protocol (absolute).
    participants: per cell. seed: the pilot seed. factors: in the file's order. heatmap: two factor names or
    None. population_file: the base population file (None: the hand-set population)."""

    path: Path
    protocol_path: Path
    participants: int
    seed: int
    factors: tuple[Factor, ...]
    heatmap: tuple[str, str] | None
    population_file: PopulationFile | None = None

    @property
    def source(self) -> str:
        """The file as errors name it."""
        return _display(self.path)

    @property
    def cell_count(self) -> int:
        """How many cells the grid has: the product of the factors' value counts."""
        return math.prod(len(f.values) for f in self.factors)

    @property
    def sessions(self) -> int:
        """How many participant sessions the whole sweep runs."""
        return self.cell_count * self.participants

    def factor(self, name: str) -> Factor:
        for f in self.factors:
            if f.name == name:
                return f
        raise KeyError(name)


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _check_factor(source: str, name: str, values: Any) -> Factor:
    key = f"factors.{name}"
    kind = name.split(".", 1)[0]
    if kind not in FACTOR_KINDS or "." not in name:
        raise ConfigError(source, key, "a factor named population.<field>, assistance.<key>, counter.<key> or "
                                       "scene.<task>.<object>.dx|dy", name)
    if not isinstance(values, list) or not values:
        raise ConfigError(source, key, "a non-empty list of values", values)
    for v in values:
        if isinstance(v, (dict, list)) or (isinstance(v, float) and not math.isfinite(v)):
            raise ConfigError(source, key, "a list of numbers, strings or booleans", v)
    # 6 and 6.0 are one value: two cells with the same inputs would be one cell run twice.
    same = {float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else repr(v) for v in values}
    if len(same) != len(values):
        raise ConfigError(source, key, "each value once", values)
    factor = Factor(name, tuple(values))
    if kind == "population":
        names = [f.name for f in fields(Population)]
        if factor.key not in names:
            raise ConfigError(source, key, f"a population field: one of {', '.join(names)}", factor.key)
        for v in values:
            try:
                Population.from_mapping({factor.key: v}, source)
            except ConfigError as exc:
                raise ConfigError(source, key, exc.expected, v) from None
    elif kind in ("assistance", "counter") and "." in factor.key:
        raise ConfigError(source, key, f"{kind}.<key>, a key of the protocol's [{kind}] table", name)
    elif kind == "scene":
        parts = factor.key.split(".")
        if len(parts) != 3 or parts[2] not in SCENE_SHIFTS:
            raise ConfigError(source, key, "scene.<task>.<object or fixture>.dx or .dy", name)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or abs(v) > MAX_SHIFT_M:
                raise ConfigError(source, key, f"shifts in metres, each within +-{MAX_SHIFT_M:g}", v)
    return factor


def load_sweep(path: Path | str) -> SweepSpec:
    """Read and check the sweep file at ``path`` (see the module docstring); ConfigError on any mistake."""
    path = Path(path).resolve()
    source = _display(path)
    top = ConfigTable(source, parse_toml(read_toml(path, source, "sweep TOML"), source))
    rel = top.string("protocol")
    protocol_path = (path.parent / rel).resolve()
    if not protocol_path.is_file():
        raise top.error("protocol", f"an existing protocol file; no file at {protocol_path}", rel)
    population_file = None
    if top.raw("population", None) is not None:  # read even when absent: a misspelt key gets "did you mean"
        rel_population = top.string("population")
        population_path = (path.parent / rel_population).resolve()
        if not population_path.is_file():
            raise top.error("population", f"an existing population file; no file at {population_path}",
                            rel_population)
        population_file = load_population_file(population_path, _display(population_path))
    from study.pilot import MAX_PARTICIPANTS

    participants = top.integer("participants", low=1, high=MAX_PARTICIPANTS)
    seed = top.integer("seed", 0, low=0)
    factor_table = top.table("factors", required=False)
    factors = tuple(_check_factor(source, name, values) for name, values in _flatten(factor_table.data).items())
    factor_table.used.update(factor_table.data)
    report = top.table("report", required=False)
    heatmap = report.raw("heatmap", None)
    report.done()
    top.done()
    names = [f.name for f in factors]
    cells = math.prod(len(f.values) for f in factors)
    if cells > MAX_CELLS:
        raise ConfigError(source, "factors", f"at most {MAX_CELLS} cells (every combination of the factors' values)",
                          f"{cells:,} cells ({' x '.join(str(len(f.values)) for f in factors)})")
    if heatmap is not None:
        if (not isinstance(heatmap, list) or len(heatmap) != 2 or len(set(map(str, heatmap))) != 2
                or any(h not in names for h in heatmap)):
            raise report.error("heatmap", f"two different factors of this file ({', '.join(names)})", heatmap)
        heatmap = (str(heatmap[0]), str(heatmap[1]))
    return SweepSpec(path, protocol_path, participants, seed, factors, heatmap, population_file)
