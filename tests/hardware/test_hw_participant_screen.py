"""The participant's heads-up display on the real arm's path: a session on the fake Gen3 and D435i with
``run --gui``'s screen in its HUD-only form (its window process on pygame's dummy video driver)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from study.inputs.scripted import ScriptedDevice, parse_script
from study.protocol import load_protocol
from study.screen.hud import MODE_Z, WAITING, hud_text
from study.session import SessionEnd, run_session
from study.storage import StudyStore
from study.survey import TerminalIO
from study.worlds.kinova import make_kinova_world
from tests.hardware.test_hw_session import ARGS, ExperimenterKeys
from tests.screen.recording import RecordingScreen

PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "pilot-short.toml"
SCRIPT = "0.0, stick=(0,-1)\n1.0, press=B\n1.2, close\n"

pytestmark = pytest.mark.slow


def test_the_heads_up_display_follows_an_attempt_on_the_arm(tmp_path, clock, robot, d435i, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    protocol = load_protocol(PROTOCOL)
    db = tmp_path / "hardware.db"
    with StudyStore.create(db, protocol) as store:
        store.enroll("P01")
    screen = RecordingScreen(protocol.viewer, hud_only=True).open()
    process = screen._process

    def world_factory(p):
        return make_kinova_world(p, ARGS, clock=clock, sleep=clock.sleep, task_keys=lambda: ExperimenterKeys(clock))

    out = io.StringIO()
    terminal = TerminalIO(io.StringIO("\nq\n"), out)  # the practice attempt, then stop
    try:
        with StudyStore.open(db) as store:
            outcome = run_session(store, "P01", world_factory, lambda context: ScriptedDevice(parse_script(SCRIPT)),
                                  terminal, display_factory=screen.attempt_display)  # fmt: skip
    finally:
        screen.close()
    assert outcome.end is SessionEnd.STOPPED, out.getvalue()
    assert process.returncode == 0
    running = [s for s in screen.shown if not s.waiting]
    assert running and running[0].label == "Practice 1 of 1"
    assert running[-1].mode == MODE_Z and running[-1].gripper_closed  # B and the trigger reached the display
    assert screen.shown[-1].waiting and WAITING in hud_text(screen.shown[-1])
