"""The simulation keeps the ``World`` contract the trial loop relies on: the protocol's time limit, not the
scene file's, ends an attempt, and the simulated operator's view (``ground_truth``) reaches the device."""

from __future__ import annotations

import dataclasses

import pytest

from study.inputs.scripted import ScriptedDevice
from study.scenes import load_scene, scene_path
from study.trial import run_attempt
from study.worlds.base import Observation
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.task_judge import GroundTruth
from vosa.assistance import Diagnostics, make_policy

pytestmark = pytest.mark.slow


class Watching(ScriptedDevice):
    """Hands off the stick; keeps the ground truths ``observe`` was shown."""

    def __init__(self) -> None:
        super().__init__([], name="hands off")
        self.truths: list[GroundTruth | None] = []

    def observe(
        self, observation: Observation, ground_truth: GroundTruth | None, diagnostics: Diagnostics | None
    ) -> None:
        self.truths.append(ground_truth)


def test_the_protocols_time_limit_overrides_the_scenes_and_the_device_sees_the_truth():
    # A scene file whose own limit (0.5 s) is shorter than the protocol's (1 s): the attempt must last 1 s.
    scene = dataclasses.replace(load_scene(scene_path("practice_teleop_grasp")), time_limit_s=0.5)
    device = Watching()
    with PyBulletWorld(renderer="tiny") as world, device:
        result = run_attempt(world, device, make_policy("teleop"), scene, control_rate_hz=10.0,
                             perception_rate_hz=2.0, time_limit_s=1.0, on_sample=lambda row: None,
                             on_intents=lambda t, s: None, seed=3)  # fmt: skip
    assert result.outcome == "failure" and "time limit" in result.reason
    assert result.completion_time_s == pytest.approx(1.0)
    assert len(device.truths) == result.ticks == 10
    assert all(isinstance(t, GroundTruth) and "soup_can" in t.objects for t in device.truths)
