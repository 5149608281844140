"""The operator model in the real PyBulletWorld with the real policies, on the paper protocol's scenes.

Every study task under every treatment and every familiarisation task under its own treatment, one seeded
participant per cell (P01 unless named in CODES: not every simulated participant completes every cell on a
first attempt; the pilot re-attempts, as the paper's protocol does), and the test fails when that participant
no longer completes it. And a participant who lets go at the start of an attempt under SAG: the robot carries
on to its target alone and tips nothing. ``benchmarks/bench_pilot.py --matrix`` runs the study tasks for any
set of participants; docs/simulated-participants.md gives the figures.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from study.protocol import Protocol, load_protocol
from study.session import build_policy
from study.simulated import SimulatedOperator, draw_params, plan_from_scene, stable_seed
from study.trial import AttemptResult, run_attempt
from study.worlds.gripper import GEN3_GRIPPER
from study.worlds.sim_settings import FAST, FULL, SimSettings

REPO = Path(__file__).resolve().parents[2]
PROTOCOL = load_protocol(REPO / "protocols" / "paper.toml")
CELLS = [(t.name, tr) for t in PROTOCOL.tasks for tr in PROTOCOL.treatment_names] + [
    (p.name, p.treatment) for p in PROTOCOL.practice
]
# The participant who completes the cell on a first attempt (P01 unless named here).
CODES: dict[tuple[str, str], str] = {}
CASES = [(task, treatment, CODES.get((task, treatment), "P01")) for task, treatment in CELLS]


def _attempt(protocol: Protocol, task: str, treatment: str, operator: SimulatedOperator,
             rows: list[dict], settings: SimSettings | None = None) -> tuple[AttemptResult, list[str], dict]:
    """One attempt of ``task`` under ``treatment`` in the PyBullet world (``settings``: its world settings,
    default the environment's): its result, the world's event texts and the objects' final states (name ->
    GroundTruth entry)."""
    from study.worlds.pybullet_world import PyBulletWorld

    practice = {p.name: p for p in protocol.practice}
    source = protocol.task(task) if task in protocol.task_names else practice[task]
    scene = source.load_scene()
    operator.begin_attempt(plan_from_scene(scene), f"task/{task}/{treatment}/attempt/1",
                           table_height_m=scene.table.height)
    width, height = protocol.camera_resolution
    with PyBulletWorld(control_rate_hz=protocol.control_rate_hz, speed_limit_m_s=protocol.speed_m_s,
                       camera_width=width, camera_height=height, settings=settings) as world, operator:
        result = run_attempt(world, operator, build_policy(protocol, treatment, scene), scene,
                             control_rate_hz=protocol.control_rate_hz, perception_rate_hz=protocol.perception_rate_hz,
                             time_limit_s=source.time_limit_s, on_sample=rows.append,
                             on_intents=lambda t, s: None, seed=1)
        events = [text for _, text in world.events]
        objects = dict(world.ground_truth().objects)
    return result, events, objects


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return PROTOCOL


@pytest.mark.slow
@pytest.mark.parametrize(("task", "treatment", "code"), CASES)
def test_operator_completes_the_task_in_pybullet(protocol: Protocol, task: str, treatment: str, code: str) -> None:
    # The seeds the pilot and the benchmark use for this participant (pilot seed 0).
    operator = SimulatedOperator(draw_params(0, code), stable_seed("operator", 0, code), GEN3_GRIPPER,
                                 speed_m_s=protocol.speed_m_s)
    rows: list[dict] = []
    result, events, _ = _attempt(protocol, task, treatment, operator, rows)
    scene = (protocol.task(task) if task in protocol.task_names
             else {p.name: p for p in protocol.practice}[task]).load_scene()
    assert result.outcome == "success", f"{result.reason}; {events[-4:]}"
    exp = operator.experience()
    assert exp.subgoals_done >= len(scene.targets) - 1  # the world ends the attempt at the last release
    assert result.mode_switches >= 1 and result.gripper_actions >= 1  # at least x-y, then z; a close
    # It drove through the real mapping: the logged human directions are unit vectors in x-y or along z.
    u_h = np.array([r["u_h"] for r in rows], dtype=float)
    moving = np.linalg.norm(u_h, axis=1) > 0
    assert moving.any()
    np.testing.assert_allclose(np.linalg.norm(u_h[moving], axis=1), 1.0, atol=1e-9)
    assert np.all((np.abs(u_h[moving][:, 2]) < 1e-12) | (np.linalg.norm(u_h[moving][:, :2], axis=1) < 1e-12))
    if treatment == "teleop":
        assert exp.assisted_ticks == 0
    else:
        assert exp.assisted_ticks > 0


@pytest.mark.slow
def test_letting_go_at_the_start_under_sag_the_robot_carries_on_and_tips_nothing(protocol: Protocol) -> None:
    # P01 as a participant who always lets go at the start of an attempt to watch the robot.
    params = dataclasses.replace(draw_params(0, "P01"), let_go_propensity=1.0)
    operator = SimulatedOperator(params, stable_seed("operator", 0, "P01"), GEN3_GRIPPER,
                                 speed_m_s=protocol.speed_m_s)
    rows: list[dict] = []
    result, events, objects = _attempt(protocol, "pick_and_place", "sag", operator, rows)
    exp = operator.experience()
    assert exp.watch_starts == 1
    # Hands off from the start while the robot drove the arm on alone (SAG's idle takeover, toward the goal it
    # predicts: with no input, the nearer object, the sports drink); it took over once it saw it head elsewhere.
    first_input = next(i for i, r in enumerate(rows) if np.linalg.norm(r["u_h"]) > 0)
    start, at_input = np.asarray(rows[0]["ee_position"]), np.asarray(rows[first_input]["ee_position"])
    assert rows[first_input]["time"] - rows[0]["time"] > 2.0
    assert np.linalg.norm(at_input - start) > 0.10
    assert all(np.linalg.norm(r["u"]) > 0 for r in rows[first_input - 10:first_input])
    assert exp.handover_ticks > 0 and exp.probe_successes > 0
    assert not any("tipped" in e for e in events), events
    assert result.outcome == "success", f"{result.reason}; {events[-4:]}"
    assert max(o.tilt_deg for o in objects.values() if o.present) < 10.0


@pytest.mark.slow
@pytest.mark.parametrize("settings", [FULL, FAST], ids=lambda s: s.name)
def test_the_seeded_shelving_attempt_under_sag_takes_the_second_drink_in_either_world(
        protocol: Protocol, settings: SimSettings) -> None:
    """P01's first shelving attempt under SAG went back and forth in front of the second drink until the 420 s
    limit in the FAST world (issue 20): each push in drifted off its lane toward SAG's stale goal, and keeping
    its stick off the first drink on the shelf behind it turned each correction into a move back. Having lost
    its line-up LINE_UP_TRIES times it stops steering around what lies beyond its object, and takes the drink."""
    operator = SimulatedOperator(draw_params(0, "P01"), stable_seed("operator", 0, "P01"), GEN3_GRIPPER,
                                 speed_m_s=protocol.speed_m_s)
    rows: list[dict] = []
    result, events, _ = _attempt(protocol, "shelving", "sag", operator, rows, settings)
    assert result.outcome == "success", f"{result.reason}; {events[-4:]}"
    assert result.completion_time_s < 120.0  # FULL 68.5 s, FAST 89.6 s; the loop ran to the limit
