"""The trial loop's contracts with its parts, declared on their base classes and called directly.

``InputDevice.observe`` (before every read: the last observation, ``World.ground_truth()``, the previous tick's
diagnostics), ``World.ground_truth`` (None by default), ``World.reset(scene, *, seed, time_limit_s)`` and
``AssistancePolicy.wants_frame`` (the policy may decline a frame it would not use).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from study.inputs.base import InputDevice
from study.inputs.scripted import ScriptedDevice, parse_script
from study.trial import run_attempt
from study.worlds.base import Observation, World
from study.worlds.task_judge import GroundTruth
from tests.study_run.doubles import SpyWorld, TeleopPolicy, reach_scene
from vosa.assistance import AssistanceConfig, AssistanceInput, AssistanceOutput, Diagnostics, make_policy

# 2 s of full stick toward +x (0.1 m at 5 cm/s) reaches the scene's target; then close the gripper.
REACH = "0.0, stick=(0,-1)\n2.0, release\n2.5, close\n"
# A can standing off the tool's path: the kinematic world's ground truth reports it.
CAN = (0.6, 0.3, 0.05)


@dataclass
class Seen:
    time: float
    ground_truth: GroundTruth | None
    diagnostics: Diagnostics | None


class WatchingDevice(ScriptedDevice):
    """A scripted stick that records what ``observe`` showed it and the clock of every ``read``."""

    def __init__(self, script: str) -> None:
        super().__init__(parse_script(script))
        self.seen: list[Seen] = []
        self.reads: list[float] = []

    def observe(
        self, observation: Observation, ground_truth: GroundTruth | None, diagnostics: Diagnostics | None
    ) -> None:
        self.seen.append(Seen(observation.time, ground_truth, diagnostics))

    def read(self, now: float | None = None):
        self.reads.append(float(now if now is not None else -1.0))
        return super().read(now)


class TruthlessWorld(SpyWorld):
    """The kinematic world knowing no truth, as the real robot: ``World``'s own ``ground_truth``."""

    def ground_truth(self) -> GroundTruth | None:
        return World.ground_truth(self)


class RecordingPolicy(TeleopPolicy):
    """The test teleop, keeping every output it gave."""

    def __init__(self) -> None:
        super().__init__()
        self.outputs: list[AssistanceOutput] = []

    def step(self, inp: AssistanceInput) -> AssistanceOutput:
        out = super().step(inp)
        self.outputs.append(out)
        return out


def _run(world, device, policy, **kw):
    with device:
        return run_attempt(world, device, policy, kw.pop("scene", reach_scene()), control_rate_hz=world.control_rate_hz,
                           perception_rate_hz=kw.pop("perception", 2.0), time_limit_s=kw.pop("limit", 10.0),
                           on_sample=lambda row: None, on_intents=lambda t, s: None, **kw)  # fmt: skip


def test_the_device_sees_the_world_and_the_last_diagnostics_before_every_read():
    world, device, policy = SpyWorld(), WatchingDevice(REACH), RecordingPolicy()
    result = _run(world, device, policy, scene=reach_scene(objects={"can": np.array(CAN)}))
    assert result.outcome == "success"
    assert len(device.seen) == len(device.reads) == result.ticks
    # Each observe shows the observation of the tick about to be read, and the truth at that same clock.
    assert [s.time for s in device.seen] == device.reads
    assert all(s.ground_truth is not None and s.ground_truth.time == s.time for s in device.seen)
    assert all(np.allclose(s.ground_truth.objects["can"].position, CAN) for s in device.seen)
    # No diagnostics before the first policy step; after it, exactly the previous tick's.
    assert device.seen[0].diagnostics is None
    assert all(seen.diagnostics is out.diagnostics for seen, out in zip(device.seen[1:], policy.outputs, strict=False))


def test_a_world_that_knows_no_truth_shows_the_device_none():
    world, device = TruthlessWorld(), WatchingDevice(REACH)
    assert world.ground_truth() is None  # the base class's default (the real robot's case)
    _run(world, device, TeleopPolicy())
    assert device.seen and all(s.ground_truth is None for s in device.seen)


def test_a_device_that_observes_nothing_is_driven_by_its_reads_alone():
    class Plain(InputDevice):
        def __init__(self) -> None:
            self.inner = ScriptedDevice(parse_script(REACH))

        def open(self) -> None:
            self.inner.open()

        def read(self, now: float | None = None):
            return self.inner.read(now)

        def close(self) -> None:
            self.inner.close()

    plain = _run(SpyWorld(), Plain(), TeleopPolicy())
    scripted = _run(SpyWorld(), ScriptedDevice(parse_script(REACH)), TeleopPolicy())
    assert plain.outcome == scripted.outcome == "success"
    assert plain.completion_time_s == pytest.approx(scripted.completion_time_s)


def test_the_world_is_reset_with_the_protocols_seed_and_time_limit():
    world = SpyWorld()
    _run(world, ScriptedDevice([]), TeleopPolicy(), limit=1.5, seed=42)
    assert (world.seed, world.time_limit_s) == (42, 1.5)
    with pytest.raises(TypeError):
        world.reset(reach_scene(), 42)  # seed and time_limit_s are keyword-only everywhere


def test_the_policy_declines_frames_it_would_not_use():
    class LateFrames(TeleopPolicy):
        def __init__(self) -> None:
            super().__init__(needs_frames=True)
            self.asked: list[float] = []

        def wants_frame(self, time: float, ee_position: np.ndarray | None = None) -> bool:
            self.asked.append(time)
            return time >= 1.5

    world, policy = SpyWorld(), LateFrames()
    _run(world, ScriptedDevice([]), policy, perception=10.0, limit=3.0)
    assert policy.asked and world.frames_requested
    assert min(world.frames_requested) == pytest.approx(1.5)  # none before the policy wanted one
    assert policy.frames_seen and policy.frames_seen == world.frames_requested[: len(policy.frames_seen)]


def test_teleop_and_sag_want_no_frames_and_vosa_does():
    config = AssistanceConfig()
    assert not make_policy("teleop", config).wants_frame(0.0)
    assert not make_policy("sag", config, oracle_goals=np.array([[0.6, 0.3, 0.05]])).wants_frame(0.0)
    assert make_policy("vosa", config).wants_frame(0.0)
