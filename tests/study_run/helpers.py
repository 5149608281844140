"""Shared set-up for the session tests: a study database on the test protocol, fake-world session wiring."""

from __future__ import annotations

import io
from pathlib import Path

from study.inputs.scripted import ScriptedDevice, parse_script
from study.protocol import load_protocol
from study.storage import StudyStore
from study.survey import TerminalIO
from tests.study_run.doubles import SpyWorld, TeleopPolicy, reach_scene

DATA = Path(__file__).resolve().parent / "data"
PROTOCOL = DATA / "run-short.toml"
REACH = "0.0, stick=(0,-1)\n2.0, release\n2.5, close\n"
NO_INPUT = ""


def make_store(tmp_path: Path, codes: tuple[str, ...] = ("P01",)) -> Path:
    db = tmp_path / "runshort.db"
    with StudyStore.create(db, load_protocol(PROTOCOL)) as store:
        for code in codes:
            store.enroll(code)
    return db


def terminal(lines: list[str]) -> tuple[TerminalIO, io.StringIO]:
    out = io.StringIO()
    return TerminalIO(io.StringIO("".join(f"{line}\n" for line in lines)), out), out


def fake_session_kwargs(scripts: dict[tuple[str, int], str] | None = None, worlds: list | None = None) -> dict:
    """run_session keyword arguments wiring the kinematic world and the fake teleop policy.

    scripts: {(step key, attempt number): script text}; every other attempt plays REACH (a success).
    """
    scripts = scripts or {}
    made = worlds if worlds is not None else []

    def world_factory(protocol):
        world = SpyWorld(control_rate_hz=protocol.control_rate_hz)
        made.append(world)
        return world

    def device_factory(context):
        return ScriptedDevice(parse_script(scripts.get((context.step.key, context.attempt_number), REACH)))

    return dict(
        world_factory=world_factory,
        device_factory=device_factory,
        scene_loader=lambda task: reach_scene(),
        policy_factory=lambda protocol, treatment, scene: TeleopPolicy(protocol.speed_m_s),
    )
