"""Hands off the stick from the start of an assisted attempt: the robot drives to an object and tips nothing.

A new participant who lets go at the start of an attempt, to see what the robot does, must see it head for
an object in the authors' world (level, forward grasps from their sensing pose), not knock one over. Run
through the study's own code path: the protocol's policy (``study.session.build_policy`` ->
``vosa.assistance.make_policy``), ``study.trial.run_attempt`` and a device that gives no input at all.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.inputs.scripted import ScriptedDevice
from study.protocol import load_protocol
from study.session import build_policy
from study.trial import run_attempt

REPO = Path(__file__).resolve().parents[2]


def _hands_off(treatment: str, seconds: float) -> tuple[object, dict, list[dict], list[str]]:
    from study.worlds.pybullet_world import PyBulletWorld

    protocol = load_protocol(REPO / "protocols" / "paper.toml")
    scene = protocol.task("pick_and_place").load_scene()
    rows: list[dict] = []
    width, height = protocol.camera_resolution
    with PyBulletWorld(control_rate_hz=protocol.control_rate_hz, speed_limit_m_s=protocol.speed_m_s,
                       camera_width=width, camera_height=height) as world:
        device = ScriptedDevice([], name="hands off")
        device.open()
        result = run_attempt(world, device, build_policy(protocol, treatment, scene), scene,
                             control_rate_hz=protocol.control_rate_hz, perception_rate_hz=protocol.perception_rate_hz,
                             time_limit_s=seconds, on_sample=rows.append, on_intents=lambda t, s: None, seed=1)
        truth = world.ground_truth().objects
        events = [text for _, text in world.events]
    return result, truth, rows, events


def _check(result: object, truth: dict, rows: list[dict], events: list[str], reach_m: float) -> None:
    # No input: the attempt runs to the time limit with nothing tipped or pushed out of place.
    assert result.outcome == "failure" and "time limit" in result.reason, (result.reason, events[-3:])
    assert all(not text.startswith("failure: tipped") for text in events)
    assert all(st.tilt_deg < 5 for st in truth.values()), {n: st.tilt_deg for n, st in truth.items()}
    starts = {"soup_can": (0.627, 0.314), "sports_drink": (0.606, 0.488)}
    for name, xy in starts.items():
        assert np.linalg.norm(truth[name].position[:2] - xy) < 0.005, name  # not pushed
    assert all(np.linalg.norm(r["u_h"]) == 0 for r in rows)  # truly hands off
    # The arm came to rest at one of the objects, at its mid-height, still in front of its centre.
    ee = np.asarray(rows[-1]["ee_position"], dtype=float)
    gaps = {n: float(np.linalg.norm(ee - truth[n].position)) for n in starts}
    nearest = min(gaps, key=gaps.get)
    assert gaps[nearest] < reach_m, gaps
    assert ee[0] < truth[nearest].position[0]
    last = np.array([r["ee_position"] for r in rows[-11:]], dtype=float)
    assert np.linalg.norm(np.diff(last, axis=0), axis=1).max() < 0.002  # at rest for the last second


@pytest.mark.slow
def test_world_hands_off_sag_drives_to_the_first_object_without_tipping_anything():
    result, truth, rows, events = _hands_off("sag", 60.0)
    # SAG's goals are the objects' mid-height centres; it stops 2 cm short (the authors' u_r is zero there).
    _check(result, truth, rows, events, reach_m=0.03)


@pytest.mark.slow
def test_world_hands_off_vosa_drives_to_a_perceived_object_without_tipping_anything():
    result, truth, rows, events = _hands_off("vosa", 60.0)
    # VOSA's intents are the front-face centroids from the wrist view (up to 3.5 cm short in x).
    _check(result, truth, rows, events, reach_m=0.06)
