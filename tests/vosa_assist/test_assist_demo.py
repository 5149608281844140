"""``vosa-study demo``: runs end to end, prints its table, is deterministic, refuses bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from typer.testing import CliRunner

from study.cli import app
from study.commands.demo import in_grasp_zone, run_demo, summarise
from study.simulated.scripted import ScriptedUser
from vosa.joystick import ControlMode, JoystickMapper
from vosa.synthetic import Cylinder, TableScene


def test_demo_prints_its_table() -> None:
    result = CliRunner().invoke(app, ["demo", "--scenes", "2", "--seed", "1"], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    out = result.output
    for header in ("treatment", "objects found", "counted right", "error (cm)", "reached", "time (s)", "input",
                   "mean alpha"):
        assert header in out
    rows = [line for line in out.splitlines() if line.startswith("│ ")]
    assert [r.split("│")[1].strip() for r in rows] == ["teleop", "sag", "vosa"]


def test_demo_is_deterministic_and_assistance_saves_input() -> None:
    first, second = run_demo(2, seed=4), run_demo(2, seed=4)
    assert first == second
    by = {t: [a for a in first if a.treatment == t] for t in ("teleop", "sag", "vosa")}
    assert all(a.reached for a in first)
    for a in by["vosa"]:
        assert a.objects_found == a.objects_true  # the geometric counter on these scenes
        assert a.centroid_error_m is not None and a.centroid_error_m < 0.03
        assert 0.0 < a.mean_alpha <= 1.0
    for a in by["teleop"]:
        assert a.mean_alpha == 0.0 and a.objects_found is None
        # The scripted user pushes at full deflection on almost every tick (not on B, nor on a retried let-go).
        assert 0.9 * a.time_s * 10 <= a.input_magnitude <= a.time_s * 10
    for i in range(2):
        assert by["sag"][i].input_magnitude < by["teleop"][i].input_magnitude
        assert by["vosa"][i].input_magnitude < by["teleop"][i].input_magnitude
    rows = summarise(first)
    assert rows[0]["treatment"] == "teleop" and rows[2]["reached"] == "2/2"


def test_scripted_user_drives_x_y_first_then_z_through_the_joystick() -> None:
    user = ScriptedUser(np.array([0.6, 0.4, 0.05]), speed_m_s=0.05, reaction_ticks=2, retry_ticks=3)
    mapper = JoystickMapper()
    cmd = mapper.map(user.act(np.array([0.3, 0.4, 0.5]), np.zeros(3), False))
    np.testing.assert_allclose(cmd.direction, [1.0, 0.0, 0.0])  # straight forward in the x-y mode
    cmd = mapper.map(user.act(np.array([0.6, 0.4, 0.5]), np.zeros(3), False))
    assert cmd.mode_switched and cmd.mode is ControlMode.Z and cmd.magnitude == 0.0
    cmd = mapper.map(user.act(np.array([0.6, 0.4, 0.5]), np.zeros(3), True))
    np.testing.assert_allclose(cmd.direction, [0.0, 0.0, -1.0])
    # The arm heading for the target by itself: the user lets go.
    cmd = mapper.map(user.act(np.array([0.6, 0.4, 0.4]), np.array([0.0, 0.0, -0.05]), True))
    assert cmd.magnitude == 0.0
    # ... and finding that the arm stopped, pushes again for retry_ticks before trying once more.
    pushes = [mapper.map(user.act(np.array([0.6, 0.4, 0.4]), np.zeros(3), True)).magnitude for _ in range(3)]
    assert pushes == [1.0, 1.0, 1.0]
    assert mapper.map(user.act(np.array([0.6, 0.4, 0.4]), np.array([0.0, 0.0, -0.05]), True)).magnitude == 0.0


def test_grasp_zone() -> None:
    scene = TableScene(objects=(Cylinder((0.6, 0.4), 0.03, 0.12),))
    assert in_grasp_zone(np.array([0.61, 0.41, 0.06]), scene, 0)
    assert not in_grasp_zone(np.array([0.63, 0.41, 0.06]), scene, 0)  # 3.2 cm off the axis
    assert not in_grasp_zone(np.array([0.6, 0.4, 0.115]), scene, 0)  # above top - 1 cm
    assert not in_grasp_zone(np.array([0.6, 0.4, 0.01]), scene, 0)  # at the table


def test_bad_scene_count_is_one_line_and_exit_code_2() -> None:
    proc = subprocess.run([sys.executable, "-m", "study", "demo", "--scenes", "0"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: --scenes: expected a whole number from 1 to 200, got 0"
    assert proc.stdout == ""


def test_the_demo_runs_the_studys_trial_loop_on_the_kinematic_world(monkeypatch) -> None:
    import study.trial

    worlds: list[str] = []
    users: list[str] = []
    real = study.trial.run_attempt

    def spy(world, device, *args, **kwargs):
        worlds.append(type(world).__name__)
        users.append(type(device).__name__)
        return real(world, device, *args, **kwargs)

    monkeypatch.setattr(study.trial, "run_attempt", spy)
    attempts = run_demo(1, seed=2)
    assert worlds == ["KinematicWorld"] * 3 and users == ["ScriptedUser"] * 3
    assert all(a.reached for a in attempts)
