"""A sweep's cells: every combination of the factors' values, each a pilot with its own inputs.

A cell's inputs are the files and settings its pilot runs on, all derived from the base protocol here and
written into its folder ``DIR/cells/<cell id>/`` (so the cell's database, which stores the protocol and its
scenes, freezes exactly what ran):

* ``protocol.toml``: the base protocol with the cell's ``assistance.*`` and ``counter.*`` values set, and
  every task's and practice task's scene pointing at the cell's own copy;
* ``scenes/<task>.toml``: a copy of each task's scene with the cell's ``scene.<task>.<name>.dx|dy`` shifts
  applied (an object moves, and the SAG oracle entry at its position with it, so SAG's knowledge stays what the
  scene says it is; a fixture moves with its placements);
* the operator population (``study.simulated.Population``): the sweep's base population file's (default the
  hand-set ``Population()``) with the cell's ``population.*`` values, stored with the pilot in its database
  (``study.pilot.prepare_pilot``, with the base file's path, SHA-256 and response model) and in ``cell.json``.

When a cell sets ``assistance.alpha_function`` to another function than the base protocol's, the base's
parameters of the other function (``alpha_low`` ... ``alpha_steepness``) are dropped, so the new function
starts from its defaults unless a factor sets them. Every cell's derived files are validated by the protocol and
scene loaders before anything is written: a value they refuse is a ConfigError naming the sweep file, the factor
and the cell.

A cell's id is ``<8 hex digits>-<factor values>``: the digits are the start of a SHA-256 over its inputs (the
derived protocol and scenes, the population, the seed and, when the base population file has one, its response
model), so the same inputs are the same cell on every run and any change of them is a new cell (a sweep without a
base population file keeps the ids it had before such files existed; one with a file whose population is the
hand-set one and no response model has the same ids as without it: the same people); the values make it
readable.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import tomli_w

from study.errors import ConfigError, UserError
from study.protocol import load_protocol
from study.simulated import Population
from study.simulated.population import population_identity
from study.sweeps.spec import Factor, SweepSpec
from vosa.arbitration import ALPHA_FUNCTIONS, DEFAULT_ALPHA_FUNCTION

PROTOCOL_FILE = "protocol.toml"
SCENES_DIR = "scenes"
CELL_FILE = "cell.json"
# The protocol keys of every alpha function's parameters (alpha_low, ..., alpha_steepness).
ALPHA_PARAMETER_KEYS: tuple[str, ...] = tuple(dict.fromkeys(
    f"alpha_{p.name}" for spec in ALPHA_FUNCTIONS.values() for p in spec.parameters))
# Two positions closer than this (m, in x-y) are the same point: an object and its oracle entry.
SAME_POINT_M = 1e-6
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass(frozen=True)
class Cell:
    """One cell: its id, its factor values in the sweep's factor order, its population, the texts of its
    derived protocol and scenes (scene paths relative to the cell folder), and the response model of the
    sweep's base population file (its ``[responses]`` table; None: the hand-set one)."""

    id: str
    settings: tuple[tuple[str, Any], ...]
    population: Population
    protocol_text: str
    scene_texts: tuple[tuple[str, str], ...]
    responses: Mapping[str, Any] | None = None

    def value(self, factor: str) -> Any:
        return dict(self.settings)[factor]

    def describe(self) -> str:
        """The cell's factor values in words: "population.skill_mean = 0.4, assistance.alpha_max = 0.6"."""
        return ", ".join(f"{name} = {value_text(v)}" for name, v in self.settings) or "the base protocol"


def value_text(value: Any) -> str:
    """A factor value as the sweep writes it: 0.4, true, piecewise."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _short(name: str) -> str:
    parts = name.split(".")
    return ".".join(parts[-2:]) if parts[0] == "scene" else parts[-1]


def _scene_refs(data: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(table, task name, scene path as written) of every task and practice task of a protocol's TOML."""
    return [(table, name, str(body.get("scene", "")))
            for table in ("tasks", "practice") for name, body in dict(data.get(table, {})).items()]


def _moved(coordinate: Any, delta: float) -> float:
    # Rounded to a nanometre so 0.46 + 0.02 is written 0.48, not 0.48000000000000004.
    return round(float(coordinate) + delta, 9)


def _shift(scene: dict[str, Any], name: str, axis: int, delta: float) -> None:
    """Move object or fixture ``name`` (checked to exist) of a scene's TOML by ``delta`` m along x (0) or y (1)."""
    for obj in scene.get("objects", []):
        if obj.get("name") == name:
            before = [float(c) for c in obj["position"][:2]]
            obj["position"][axis] = _moved(obj["position"][axis], delta)
            for point in scene.get("oracle", {}).get("positions", []):
                if all(abs(float(point[i]) - before[i]) < SAME_POINT_M for i in (0, 1)):
                    point[axis] = _moved(point[axis], delta)
            return
    for fixture in scene.get("fixtures", []):
        if fixture.get("name") == name:
            fixture["position"][axis] = _moved(fixture["position"][axis], delta)
            for placement in scene.get("placements", []):
                if placement.get("fixture") == name:
                    placement["position"][axis] = _moved(placement["position"][axis], delta)
            return


class _Base:
    """The base protocol's TOML and its scenes' TOML, read once."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self.protocol = load_protocol(spec.protocol_path)  # a ConfigError here names the protocol itself
        self.data = tomllib.loads(self.protocol.text)
        self.scenes: dict[str, dict[str, Any]] = {}  # task name -> scene TOML
        base = spec.protocol_path.parent
        for _, task, rel in _scene_refs(self.data):
            self.scenes[task] = tomllib.loads((base / rel).read_text(encoding="utf-8"))
        for factor in spec.factors:
            if factor.kind == "scene":
                self._check_scene_factor(factor)

    def _check_scene_factor(self, factor: Factor) -> None:
        task, name, _ = factor.key.split(".")
        key = f"factors.{factor.name}"
        if task not in self.scenes:
            raise ConfigError(self.spec.source, key, f"a task or practice task of {self.protocol.path.name} "
                                                     f"({', '.join(self.scenes)})", task)
        scene = self.scenes[task]
        names = [o.get("name") for o in scene.get("objects", [])] + [f.get("name") for f in scene.get("fixtures", [])]
        if name not in names:
            raise ConfigError(self.spec.source, key, f"an object or fixture of task {task}'s scene "
                                                     f"({', '.join(map(str, names))})", name)

    def derive(self, settings: Mapping[str, Any]) -> tuple[str, dict[str, str], Population]:
        """(protocol text, {scene path: text}, population) of a cell with ``settings``."""
        data = copy.deepcopy(self.data)
        population_values: dict[str, Any] = {}
        for name, value in settings.items():
            kind, key = name.split(".", 1)
            if kind == "population":
                population_values[key] = value
            elif kind in ("assistance", "counter"):
                data.setdefault(kind, {})[key] = value
        assistance = data.get("assistance", {})
        base_function = self.data.get("assistance", {}).get("alpha_function", DEFAULT_ALPHA_FUNCTION)
        if assistance.get("alpha_function", base_function) != base_function:
            for key in ALPHA_PARAMETER_KEYS:
                if f"assistance.{key}" not in settings:
                    assistance.pop(key, None)
        counter = data.get("counter", {})
        if "weights" in counter:
            if counter.get("kind") == "yolo" or "counter.weights" in settings:
                # Relative to the base protocol (a factor's too), wherever the cell's protocol is written.
                counter["weights"] = str((self.spec.protocol_path.parent / str(counter["weights"])).resolve())
            else:
                del counter["weights"]  # a cell that counts without YOLO names no weights
        scenes: dict[str, str] = {}
        for table, task, _ in _scene_refs(data):
            scene = copy.deepcopy(self.scenes[task])
            for name, value in settings.items():
                parts = name.split(".")
                if parts[0] == "scene" and parts[1] == task:
                    _shift(scene, parts[2], 0 if parts[3] == "dx" else 1, float(value))
            rel = f"{SCENES_DIR}/{task}.toml"
            data[table][task]["scene"] = rel
            scenes[rel] = tomli_w.dumps(scene)
        base_population = self.spec.population_file.population if self.spec.population_file else Population()
        population = Population.from_mapping({**asdict(base_population), **population_values}, self.spec.source)
        return tomli_w.dumps(data), scenes, population


def _validate(spec: SweepSpec, cell: Cell) -> None:
    """Load the cell's derived protocol and scenes with the real loaders; a refusal names the sweep's factor."""
    with tempfile.TemporaryDirectory(prefix="vosa-sweep-") as tmp:
        folder = Path(tmp)
        _write_files(folder, cell)
        try:
            load_protocol(folder / PROTOCOL_FILE).load_scenes()
        except ConfigError as exc:
            names = [name for name, _ in cell.settings]
            where = f"in the cell {cell.describe()}"
            if Path(exc.file).name == PROTOCOL_FILE:
                factor = exc.key if exc.key in names else next(
                    (n for n in names if n.startswith("assistance.") or n.startswith("counter.")), exc.key)
            else:
                task = Path(exc.file).stem
                factor = next((n for n in names if n.startswith(f"scene.{task}.")), f"scene.{task}")
                where = f"the scene's {exc.key}; {where}"
            raise ConfigError(spec.source, f"factors.{factor}", f"{exc.expected} ({where})", exc.got) from None


def plan_cells(spec: SweepSpec) -> list[Cell]:
    """Every cell of the sweep's grid, in the order of ``itertools.product`` over the factors, each validated
    (see the module docstring). Nothing is written."""
    base = _Base(spec)
    responses = None if spec.population_file is None else spec.population_file.responses_table
    cells = []
    for combo in itertools.product(*(f.values for f in spec.factors)):
        settings = tuple(zip((f.name for f in spec.factors), combo, strict=True))
        body, scenes, population = base.derive(dict(settings))
        inputs: dict[str, Any] = {"protocol": body, "scenes": scenes, "population": population_identity(population),
                                  "seed": spec.seed}
        if responses is not None:
            inputs["responses"] = dict(responses)  # absent otherwise: the ids of sweeps without one are kept
        digest = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()
        label = "-".join(f"{_short(name)}={value_text(v)}" for name, v in settings) or "baseline"
        cell_id = f"{digest[:8]}-{_UNSAFE.sub('-', label)[:64]}"
        header = (f"# Derived by vosa-study sweep from {spec.protocol_path.name} ({spec.source}) for the cell "
                  f"{cell_id}:\n# {Cell(cell_id, settings, population, '', ()).describe()}\n\n")
        cell = Cell(cell_id, settings, population, header + body, tuple(sorted(scenes.items())), responses)
        _validate(spec, cell)
        cells.append(cell)
    return cells


def _write_atomic(path: Path, text: str) -> None:
    if path.is_file() and path.read_text(encoding="utf-8") == text:
        return  # a rerun leaves the cell's files as they were
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def _write_files(folder: Path, cell: Cell) -> None:
    for rel, text in cell.scene_texts:
        _write_atomic(folder / rel, text)
    _write_atomic(folder / PROTOCOL_FILE, cell.protocol_text)


def materialise(cell: Cell, folder: Path, spec: SweepSpec) -> Path:
    """Write the cell's protocol, scenes and ``cell.json`` into ``folder`` (kept when already there and the
    same; a folder whose files differ is refused: they were edited by hand). Returns the protocol's path."""
    for rel, text in (*cell.scene_texts, (PROTOCOL_FILE, cell.protocol_text)):
        path = folder / rel
        if path.exists() and path.read_text(encoding="utf-8") != text:
            raise UserError(f"{path}: differs from what the sweep derives for the cell {cell.id}; restore it or "
                            f"remove the folder {folder} to run the cell anew")
    _write_files(folder, cell)
    _write_atomic(folder / CELL_FILE, json.dumps({
        "id": cell.id,
        "settings": dict(cell.settings),
        "population": asdict(cell.population),
        "seed": spec.seed,
        "participants": spec.participants,
        "base_protocol": str(spec.protocol_path),
        "sweep": str(spec.path),
        **({} if spec.population_file is None else {"population_file": spec.population_file.record()}),
    }, indent=2) + "\n")
    return folder / PROTOCOL_FILE
