"""A whole scripted participant through the session runner (study/session.py) on the fake Gen3 and D435i."""

from __future__ import annotations

import io
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from study.inputs.scripted import ScriptedDevice, parse_script
from study.protocol import load_protocol
from study.session import SessionEnd, run_session
from study.storage import StudyStore
from study.survey import TerminalIO
from study.worlds.kinova import make_kinova_world

PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "pilot-short.toml"
ARGS = {"kinova_ip": "10.0.0.7", "kinova_username": "lab", "kinova_password": "s3cret", "experimenter_keys": False}
# Stick up (+x) for a second, close the gripper, open it again: the participant's whole attempt.
SCRIPT = "0.0, stick=(0,-1)\n1.0, release\n1.5, close\n2.5, open\n"
CONFIRM_AT_S = 3.0


class ExperimenterKeys:
    """The experimenter presses ``s`` (success) CONFIRM_AT_S seconds into each attempt (the world's clock)."""

    made: ClassVar[list[ExperimenterKeys]] = []

    def __init__(self, clock) -> None:
        self.clock, self.start, self.closed = clock, clock(), False
        ExperimenterKeys.made.append(self)

    def poll(self) -> str | None:
        return "s" if self.clock() - self.start >= CONFIRM_AT_S - 1e-9 else None

    def close(self) -> None:
        self.closed = True


def test_a_scripted_participant_runs_a_whole_session_on_the_fake_hardware(tmp_path, clock, robot, d435i,
                                                                          monkeypatch):
    from study.worlds.realsense import RealSenseCamera

    frames = []
    latest = RealSenseCamera.latest

    def counting_latest(self):
        capture = latest(self)
        frames.append(capture.intrinsics)
        return capture

    monkeypatch.setattr(RealSenseCamera, "latest", counting_latest)
    protocol = load_protocol(PROTOCOL)
    db = tmp_path / "hardware.db"
    with StudyStore.create(db, protocol) as store:
        store.enroll("P01")
    worlds = []

    def world_factory(p):
        world = make_kinova_world(p, ARGS, clock=clock, sleep=clock.sleep, task_keys=lambda: ExperimenterKeys(clock))
        worlds.append(world)
        return world

    lines = [""]  # practice: start
    for _ in range(3):
        lines += ["s", "5", "3", "y"]  # start, helpfulness, frustration, confirm
    lines += ["II", "steady", "y"]
    out = io.StringIO()
    terminal = TerminalIO(io.StringIO("".join(f"{line}\n" for line in lines)), out)
    ExperimenterKeys.made.clear()
    with StudyStore.open(db) as store:
        outcome = run_session(store, "P01", world_factory,
                              lambda context: ScriptedDevice(parse_script(SCRIPT)), terminal)
        assert outcome.end is SessionEnd.COMPLETED, out.getvalue()
        attempts = store.attempts("P01")
        assert [a.outcome for a in attempts] == ["success"] * 4
        # Success is the experimenter's confirmation, 3 s into each attempt (world clock).
        assert all(a.completion_time_s == pytest.approx(CONFIRM_AT_S, abs=0.11) for a in attempts)
        # One second of full stick: input magnitude 10 (the authors' units).
        assert all(a.input_magnitude == pytest.approx(10.0, abs=1.01) for a in attempts)
        rows = store.trajectory(attempts[1].id)
        assert len(rows) >= 25
        (answers, prefs) = (store.answers("P01"), store.preferences("P01"))
        assert len(answers) == 6 and prefs[0].preference == "II"
    assert len(worlds) == 1 and worlds[0]._closed
    names = robot.names()
    # Each attempt: Home at reset, the gripper closed (1.0) and opened (0.0) as scripted.
    assert names.count("ExecuteAction") >= 4
    grips = [p["gripper"]["finger"][0]["value"] for _, n, p in robot.calls if n == "SendGripperCommand"]
    assert grips.count(1.0) == 4
    # The arm moved under the participant's stick, in the base frame's +x at the protocol's 5 cm/s.
    moving = [p["twist"] for _, n, p in robot.calls if n == "SendTwistCommand" and p["twist"]["linear_x"] > 0]
    assert moving and all(t["linear_x"] <= 0.05 + 1e-9 for t in moving)
    # After every attempt and at the end: zero twist and Stop, the session closed last.
    i_close = names.index("CloseSession")
    assert names[i_close - 3:i_close - 1] == ["SendTwistCommand", "Stop"]
    assert all(k.closed for k in ExperimenterKeys.made) and len(ExperimenterKeys.made) == 4
    # VOSA asked for frames at the protocol's resolution (320x240), streamed as 640x480 and downscaled.
    assert frames and all((k.width, k.height) == (320, 240) for k in frames)
    assert robot.sessions_closed == 1


def test_a_lost_input_device_stops_the_arm_through_the_trial_loop(make_world, robot):
    from study.trial import DISCONNECTED, run_attempt
    from vosa.assistance import make_policy

    world = make_world()
    device = ScriptedDevice(parse_script("0.0, stick=(0,-1)\n0.8, unplug\n"))
    with device:
        result = run_attempt(world, device, make_policy("teleop"), None, control_rate_hz=10.0,
                             perception_rate_hz=2.0, time_limit_s=30.0, on_sample=lambda row: None,
                             on_intents=lambda t, s: None)
    assert result.outcome == "interrupted" and result.reason == DISCONNECTED
    calls = robot.calls
    last_moving = max(i for i, (_, n, p) in enumerate(calls) if n == "SendTwistCommand" and p["twist"]["linear_x"])
    after = [n for _, n, _ in calls[last_moving + 1:] if n != "RefreshFeedback"]
    assert after[:2] == ["SendTwistCommand", "Stop"]
    zero = calls[last_moving + 1:]
    assert next(p for _, n, p in zero if n == "SendTwistCommand")["twist"]["linear_x"] == 0.0
    assert np.allclose(robot.linear, 0.0)
