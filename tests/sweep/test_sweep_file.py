"""The sweep file and its cells: what is accepted, what is refused in one line before anything runs, and what
each cell's derived protocol, scenes and population are."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from study.errors import ConfigError
from study.protocol import load_protocol
from study.simulated import Population
from study.sweeps.cells import materialise, plan_cells
from study.sweeps.spec import load_sweep

REPO = Path(__file__).resolve().parents[2]
TINY = Path(__file__).parent / "protocols" / "tiny.toml"
PICK_AND_PLACE = REPO / "protocols" / "pilot-short.toml"


def _sweep(tmp_path: Path, body: str, protocol: Path = TINY) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(f'protocol = "{protocol}"\nparticipants = 2\nseed = 1\n{body}', encoding="utf-8")
    return path


def test_a_grid_is_every_combination_with_stable_readable_ids(tmp_path: Path) -> None:
    path = _sweep(tmp_path, '[factors]\n"population.skill_mean" = [0.4, 0.8]\n'
                            '[factors.assistance]\nalpha_max = [0.5, 0.6, 0.8]\n')
    spec = load_sweep(path)
    assert [f.name for f in spec.factors] == ["population.skill_mean", "assistance.alpha_max"]
    cells = plan_cells(spec)
    assert len(cells) == 6
    assert len({c.id for c in cells}) == 6
    assert cells[1].id.endswith("-skill_mean=0.4-alpha_max=0.6")
    assert [c.id for c in plan_cells(load_sweep(path))] == [c.id for c in cells]  # the same on every run
    assert cells[1].population == Population(skill_mean=0.4)
    assert tomllib.loads(cells[1].protocol_text)["assistance"]["alpha_max"] == 0.6
    # Another seed is another cell.
    other = tmp_path / "other"
    other.mkdir()
    text = path.read_text().replace("seed = 1", "seed = 2")
    (other / "sweep.toml").write_text(text)
    assert {c.id for c in plan_cells(load_sweep(other / "sweep.toml"))}.isdisjoint({c.id for c in cells})


def test_a_cell_folder_holds_a_protocol_the_loader_reads_with_its_own_scenes(tmp_path: Path) -> None:
    spec = load_sweep(_sweep(tmp_path, '[factors]\n"assistance.alpha_function" = ["sigmoid"]\n'
                                       '"assistance.alpha_midpoint" = [0.5]\n'
                                       '"scene.pick_and_place.soup_can.dx" = [0.03]\n'
                                       '"scene.pick_and_place.soup_can.dy" = [-0.02]\n'))
    (cell,) = plan_cells(spec)
    protocol_path = materialise(cell, tmp_path / "cell", spec)
    protocol = load_protocol(protocol_path)
    assert protocol.assistance.alpha_function == "sigmoid"
    # The base's piecewise thresholds were dropped; the sigmoid's midpoint is the factor's, its steepness default.
    assert protocol.assistance.alpha_params == {"midpoint": 0.5, "steepness": 20.0}
    task = protocol.task("pick_and_place")
    assert task.scene_path == (tmp_path / "cell" / "scenes" / "pick_and_place.toml").resolve()
    scene = task.load_scene()
    assert scene.object("soup_can").position.tolist() == pytest.approx([0.58, 0.38])
    # SAG's oracle entry at the can moved with it (its knowledge stays accurate).
    assert scene.oracle_goals[0, :2].tolist() == pytest.approx([0.58, 0.38])
    base = load_protocol(TINY).task("pick_and_place").load_scene()
    assert base.object("soup_can").position.tolist() == pytest.approx([0.55, 0.40])
    # Written again unchanged: kept; edited by hand: refused.
    materialise(cell, tmp_path / "cell", spec)
    (tmp_path / "cell" / "protocol.toml").write_text(cell.protocol_text + "\n# edited\n")
    with pytest.raises(Exception, match="differs from what the sweep derives"):
        materialise(cell, tmp_path / "cell", spec)


def test_a_fixture_shift_moves_its_placements(tmp_path: Path) -> None:
    spec = load_sweep(_sweep(tmp_path, '[factors]\n"scene.pick_and_place.pedestal_front.dy" = [0.02]\n',
                             protocol=PICK_AND_PLACE))
    (cell,) = plan_cells(spec)
    materialise(cell, tmp_path / "cell", spec)
    moved = load_protocol(tmp_path / "cell" / "protocol.toml").task("pick_and_place").load_scene()
    base = load_protocol(PICK_AND_PLACE).task("pick_and_place").load_scene()
    placement = next(p for p in base.placements if p.fixture == "pedestal_front")
    after = next(p for p in moved.placements if p.fixture == "pedestal_front")
    assert after.position[1] == pytest.approx(placement.position[1] + 0.02)
    assert after.position[0] == pytest.approx(placement.position[0])


@pytest.mark.parametrize(("body", "message"), [
    ("colour = 1\n", "colour: expected no such key"),
    ('[factors]\n"operator.skill" = [1]\n', "factors.operator.skill: expected a factor named population."),
    ('[factors]\n"population.skil_mean" = [0.5]\n', "factors.population.skil_mean: expected a population field"),
    ('[factors]\n"population.skill_mean" = [0.5, 1.2]\n',
     "factors.population.skill_mean: expected a number > 0 and < 1, got 1.2"),
    ('[factors]\n"population.skill_mean" = []\n', "factors.population.skill_mean: expected a non-empty list"),
    ('[factors]\n"population.skill_mean" = [0.5, 0.5]\n', "factors.population.skill_mean: expected each value once"),
    ('[factors]\n"population.trust_concentration" = [6, 6.0]\n', "trust_concentration: expected each value once"),
    # Assistance and counter keys are whatever the protocol loader accepts: refused by it, named in the sweep.
    ('[factors]\n"assistance.alpha_maxx" = [0.5]\n', "factors.assistance.alpha_maxx: expected no such key"),
    ('[factors]\n"assistance.alpha_max" = [0.5, 1.5]\n', "factors.assistance.alpha_max: expected a number"),
    ('[factors]\n"assistance.alpha_function" = ["cubic"]\n', "factors.assistance.alpha_function: expected"),
    ('[factors]\n"counter.kind" = ["oracle"]\n', "factors.counter.kind: expected"),
    ('[factors]\n"scene.shelving.soup_can.dx" = [0.01]\n',
     "factors.scene.shelving.soup_can.dx: expected a task or practice task"),
    ('[factors]\n"scene.pick_and_place.mug.dx" = [0.01]\n',
     "factors.scene.pick_and_place.mug.dx: expected an object or fixture of task pick_and_place's scene"),
    ('[factors]\n"scene.pick_and_place.soup_can.dz" = [0.01]\n', "expected scene.<task>.<object or fixture>.dx"),
    ('[factors]\n"scene.pick_and_place.soup_can.dx" = [2.0]\n', "expected shifts in metres, each within +-0.5"),
    # A shift the scene loader refuses (off the table's workspace).
    ('[factors]\n"scene.pick_and_place.soup_can.dx" = [0.0, -0.45]\n', "factors.scene.pick_and_place.soup_can"),
    ('[factors]\n"population.skill_mean" = [0.5]\n[report]\nheatmap = ["population.skill_mean", "x"]\n',
     "report.heatmap: expected two different factors"),
])
def test_mistakes_are_refused_in_one_line_naming_the_sweep_file_and_key(tmp_path: Path, body: str,
                                                                        message: str) -> None:
    path = _sweep(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        plan_cells(load_sweep(path))
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "\n" not in text
    assert message in text


def test_the_command_refuses_a_bad_sweep_with_exit_2_and_writes_nothing(tmp_path: Path) -> None:
    path = _sweep(tmp_path, '[factors]\n"assistance.alpha_max" = [0.5, 1.5]\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "study", "sweep", str(path), "--out", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "factors.assistance.alpha_max" in lines[0], proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("path", sorted((REPO / "protocols" / "sweeps").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_sweep_file_plans(path: Path) -> None:
    spec = load_sweep(path)
    cells = plan_cells(spec)
    assert len(cells) == math.prod(len(f.values) for f in spec.factors) and spec.heatmap is not None
