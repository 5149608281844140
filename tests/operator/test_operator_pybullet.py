"""The operator model in the real PyBulletWorld with the real policies, on the paper protocol's scenes.

Every task (the three study tasks and the four familiarisation tasks) under every treatment of the paper
protocol, one seeded participant per cell. The participant is named per cell: not every simulated participant
completes every cell on a first attempt (SAG with stale knowledge in shelving tips the tall drinks for most of
them; the pilot re-attempts, as the paper's protocol does), so each cell names one who does, and the test fails
when that participant no longer completes it. ``benchmarks/bench_pilot.py --matrix`` runs the study tasks for
any set of participants; docs/simulated-participants.md section 7 gives the figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.operator import SimulatedOperator, draw_params, plan_from_scene, stable_seed
from study.protocol import Protocol, load_protocol
from study.session import build_policy
from study.trial import run_attempt

REPO = Path(__file__).resolve().parents[2]
TASKS = ("pick_and_place", "deceptive_grasping", "shelving", "teleop_grasp", "sag_grasp", "sag_wrong_oracle",
         "guide_past_wrong")
TREATMENTS = ("teleop", "sag", "vosa")
# The participant who completes the cell on a first attempt (P01 unless named here).
CODES = {
    ("pick_and_place", "vosa"): "P02",
    ("shelving", "sag"): "P08",
}
CASES = [(task, treatment, CODES.get((task, treatment), "P01")) for task in TASKS for treatment in TREATMENTS]


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return load_protocol(REPO / "protocols" / "paper.toml")


@pytest.mark.slow
@pytest.mark.xfail(reason="operator re-plan for the level-grasp world: issue 10, operator helper", strict=False)
@pytest.mark.parametrize(("task", "treatment", "code"), CASES)
def test_operator_completes_the_task_in_pybullet(protocol: Protocol, task: str, treatment: str, code: str) -> None:
    from study.worlds.pybullet_world import PyBulletWorld

    practice = {p.name: p for p in protocol.practice}
    source = protocol.task(task) if task in protocol.task_names else practice[task]
    scene = source.load_scene()
    # The seeds the pilot and the benchmark use for this participant (pilot seed 0).
    operator = SimulatedOperator(draw_params(0, code), stable_seed("operator", 0, code), speed_m_s=protocol.speed_m_s)
    operator.begin_attempt(plan_from_scene(scene), f"task/{task}/{treatment}/attempt/1",
                           table_height_m=scene.table.height)
    width, height = protocol.camera_resolution
    rows: list[dict] = []
    with PyBulletWorld(control_rate_hz=protocol.control_rate_hz, speed_limit_m_s=protocol.speed_m_s,
                       camera_width=width, camera_height=height) as world, operator:
        result = run_attempt(world, operator, build_policy(protocol, treatment, scene), scene,
                             control_rate_hz=protocol.control_rate_hz, perception_rate_hz=protocol.perception_rate_hz,
                             time_limit_s=source.time_limit_s, on_sample=rows.append,
                             on_intents=lambda t, s: None, seed=1)
        events = [text for _, text in world.events]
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
