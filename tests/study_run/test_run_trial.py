"""The trial loop against a kinematic World double: measures, outcomes, safety ordering, frames."""

from __future__ import annotations

import numpy as np
import pytest

from study.inputs.scripted import ScriptedDevice, parse_script
from study.trial import DISCONNECTED, run_attempt
from tests.study_run.doubles import SpyWorld, TeleopPolicy, reach_scene


def attempt(world, script, policy=None, *, rate=None, perception=2.0, limit=10.0, **kw):
    device = ScriptedDevice(parse_script(script))
    device.open()
    samples, intents = [], []
    result = run_attempt(
        world,
        device,
        policy or TeleopPolicy(),
        kw.pop("scene", reach_scene()),
        control_rate_hz=rate or world.control_rate_hz,
        perception_rate_hz=perception,
        time_limit_s=limit,
        on_sample=samples.append,
        on_intents=lambda t, s: intents.append((t, s)),
        **kw,
    )
    return result, samples


# 2 s of full stick toward +x (0.1 m at 5 cm/s) reaches the target; then close the gripper.
REACH = "0.0, stick=(0,-1)\n2.0, release\n2.5, close\n"


@pytest.mark.parametrize("rate", [10.0, 30.0])
def test_success_measures_and_trajectory(rate):
    world = SpyWorld(control_rate_hz=rate)
    result, samples = attempt(world, REACH)
    assert result.outcome == "success" and result.reason == ""
    # the close edge is read at the first tick at or after 2.5 s; success is seen at the end of that tick
    assert result.completion_time_s == pytest.approx(2.5 + 1 / rate, abs=1e-9)
    assert result.input_integral_s == pytest.approx(2.0, abs=1e-9)
    assert result.input_magnitude == pytest.approx(20.0, abs=1e-9)
    assert result.gripper_actions == 1 and result.mode_switches == 0
    assert len(samples) == result.ticks == round((2.5 + 1 / rate) * rate)
    assert samples[0]["time"] == 0.0 and samples[5]["u_h"] == (1.0, 0.0, 0.0) and samples[-1]["u_h"] == (0, 0, 0)
    assert samples[5]["ee_position"][0] == pytest.approx(0.5 + 0.05 * 5 / rate)
    keys = {"time", "ee_position", "u_h", "u_r", "u", "alpha", "predicted_index", "predicted_goal", "confidences"}
    assert keys | {"phase", "mode", "gripper_closed"} <= samples[0].keys()
    assert world.calls[-1] == "stop"


def test_input_magnitude_is_rate_independent():
    # the same stick history (0.7 s full, 1.3 s half... normalised to unit, 0.9 s released, 1.2 s full)
    script = "0.0, stick=(0,-1)\n0.7, stick=(0.5,0)\n2.0, release\n2.9, stick=(0,1)\n4.1, release\n"
    values = {}
    for rate in (10.0, 30.0):
        result, _ = attempt(SpyWorld(control_rate_hz=rate), script, limit=5.0)
        assert result.outcome == "failure" and result.reason.startswith("time limit")
        values[rate] = (result.input_magnitude, result.input_integral_s)
    assert values[10.0][1] == pytest.approx(0.7 + 1.3 + 1.2, abs=1e-9)
    assert values[10.0][0] == pytest.approx(32.0, abs=1e-9)
    assert values[30.0] == pytest.approx(values[10.0], abs=1e-9)


def test_world_failure_ends_the_attempt_with_its_reason():
    result, _ = attempt(SpyWorld(fail_at_s=1.0), REACH)
    assert result.outcome == "failure" and result.reason == "tipped: can 60 deg"
    assert result.completion_time_s == pytest.approx(1.0)


class ExplodingLogger:
    def __init__(self, world, at):
        self.world, self.at, self.n = world, at, 0

    def __call__(self, sample):
        self.n += 1
        if self.n >= self.at:
            self.world.calls.append("log-raised")
            raise OSError("disk full")


@pytest.mark.parametrize("where", ["policy", "logger", "world"])
def test_any_exception_stops_the_world_before_anything_else(where):
    world = SpyWorld()
    policy = TeleopPolicy(raise_at_tick=4 if where == "policy" else None)
    on_sample = ExplodingLogger(world, 4) if where == "logger" else (lambda s: None)
    if where == "world":
        original = world.step

        def step(command, want_frame=False):
            if world.ticks == 3:
                world.calls.append("step-raised")
                raise RuntimeError("physics server died")
            return original(command, want_frame)

        world.step = step
    device = ScriptedDevice(parse_script(REACH))
    device.open()
    with pytest.raises((RuntimeError, OSError)):
        run_attempt(
            world, device, policy, reach_scene(), control_rate_hz=10, perception_rate_hz=2, time_limit_s=10,
            on_sample=on_sample, on_intents=lambda t, s: None,
        )  # fmt: skip
    # the last thing before the exception left the loop was the failing call; the next is stop
    last_step = max(i for i, c in enumerate(world.calls) if c in ("step", "status"))
    assert world.calls[last_step + 1 :][-1] == "stop"
    if where != "policy":
        marker = {"logger": "log-raised", "world": "step-raised"}[where]
        assert world.calls[world.calls.index(marker) + 1] == "stop"
    assert world.stops >= 1


def test_ctrl_c_stops_the_arm_first_and_reports_interrupted():
    world = SpyWorld()

    def on_sample(sample):
        if sample["time"] >= 0.5:
            world.calls.append("sigint")
            raise KeyboardInterrupt

    device = ScriptedDevice(parse_script(REACH))
    device.open()
    result = run_attempt(
        world, device, TeleopPolicy(), reach_scene(), control_rate_hz=10, perception_rate_hz=2, time_limit_s=10,
        on_sample=on_sample, on_intents=lambda t, s: None,
    )  # fmt: skip
    assert world.calls[world.calls.index("sigint") + 1] == "stop"
    assert result.outcome == "interrupted" and result.completion_time_s == pytest.approx(0.5)


def test_unplugged_joystick_stops_the_arm_and_tells_the_experimenter():
    world = SpyWorld()
    messages = []

    class Display:
        def update(self, status):
            pass

        def message(self, text):
            messages.append(text)

    result, _ = attempt(world, "0.0, stick=(0,-1)\n1.0, unplug\n", display=Display())
    # Not the participant's failure: the attempt is interrupted (kept, and repeated when the session resumes).
    assert result.outcome == "interrupted" and result.reason == DISCONNECTED
    assert result.completion_time_s == pytest.approx(1.0)
    # the world saw no command after the unplug: stop came straight after the last step/status
    assert world.calls[-2:] == ["stop", "stop"] and len(world.commands) == 10
    assert messages and DISCONNECTED in messages[0]


@pytest.mark.parametrize(("perception", "expected"), [(2.0, 6), (10.0, 30)])
def test_frames_only_when_needed_and_at_the_perception_rate(perception, expected):
    world = SpyWorld()
    policy = TeleopPolicy(needs_frames=True)
    attempt(world, "", policy, perception=perception, limit=3.0)
    assert len(world.frames_requested) == expected
    assert np.allclose(np.diff(world.frames_requested), 1 / min(perception, 10.0))
    assert policy.frames_seen and policy.frames_seen == world.frames_requested[: len(policy.frames_seen)]
    world2 = SpyWorld()
    attempt(world2, "", TeleopPolicy(needs_frames=False), limit=3.0)
    assert world2.frames_requested == []


def test_should_stop_aborts():
    world = SpyWorld()
    result, _ = attempt(world, REACH, should_stop=lambda: ("aborted", "experimenter") if world.time >= 1.0 else None)
    assert result.outcome == "aborted" and result.reason == "experimenter"
    assert result.completion_time_s == pytest.approx(1.0)


def test_rich_live_status_renders_phase_words_time_mode_gripper_input_alpha_and_goal():
    import io

    from rich.console import Console

    from study.trial import LiveStatus, RichStatusDisplay

    buffer = io.StringIO()
    display = RichStatusDisplay(Console(file=buffer, force_terminal=True, color_system=None, width=200), refresh_hz=1e6)
    display.update(LiveStatus("Treatment II", "active_sensing", 3.25, 60.0, 12.5, 0.64, np.array([0.6, 0.2, 0.05]),
                              mode="z", gripper_closed=True))
    display.message("input device disconnected: the arm is stopped")
    display.close()
    text = buffer.getvalue()
    for fragment in ("Treatment II", "looking again after a release", "3.2 / 60 s", "mode z", "gripper closed",
                     "input   12.5", "alpha 0.64", "(0.60, 0.20, 0.05) m", "disconnected"):  # fmt: skip
        assert fragment in text
    assert "active_sensing" not in text and "_" not in text


def test_the_live_line_says_why_alpha_is_above_alpha_max_in_the_hands_off_takeover():
    import dataclasses
    import io

    from rich.console import Console

    from study.trial import TAKEOVER_WORDS, LiveStatus, RichStatusDisplay

    class TakeoverPolicy(TeleopPolicy):
        """The arbitration's idle takeover: alpha 1 with the stick at rest (vosa.arbitration)."""

        def step(self, inp):
            out = super().step(inp)
            hands_off = not np.any(inp.human.direction)
            d = dataclasses.replace(out.diagnostics, alpha=1.0 if hands_off else 0.8, takeover=hands_off)
            return dataclasses.replace(out, diagnostics=d)

    class Recorder:
        def __init__(self):
            self.seen = []

        def update(self, status):
            self.seen.append(status)

        def message(self, text):
            pass

        def close(self):
            pass

    recorder = Recorder()
    attempt(SpyWorld(), REACH, TakeoverPolicy(), display=recorder)
    assert {(s.alpha, s.takeover) for s in recorder.seen} == {(0.8, False), (1.0, True)}
    buffer = io.StringIO()
    display = RichStatusDisplay(Console(file=buffer, force_terminal=True, color_system=None, width=250), refresh_hz=1e6)
    hands_off = next(s for s in recorder.seen if s.takeover)
    display.update(hands_off)
    display.update(dataclasses.replace(hands_off, alpha=0.8, takeover=False))
    display.close()
    assert f"alpha 1.00{TAKEOVER_WORDS}" in buffer.getvalue() and "hands off" in TAKEOVER_WORDS
    assert buffer.getvalue().count("hands off") == 1  # alpha 0.80 with the stick held says nothing more
    assert LiveStatus("x", "grasping", 0.0, 1.0, 0.0, 0.5, None).takeover is False


def test_the_protocols_time_limit_and_the_seed_reach_the_world():
    world = SpyWorld()
    attempt(world, REACH, limit=7.5, seed=11)
    assert (world.time_limit_s, world.seed) == (7.5, 11)
