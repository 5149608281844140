"""The intent offset from a protocol file to VOSA's goals: ``[perception] intent_offset_m``.

Protocol -> ``Protocol.perception_config()`` -> the scene's crop on top (``study.session.build_policy``) ->
``VosaPolicy`` -> ``perceive`` adds it to every centroid; the policy's goals are the offset intents.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from study.errors import ConfigError
from study.protocol import load_protocol
from study.session import build_policy
from tests.vosa_perception.helpers import INTRINSICS
from vosa.assistance import AssistanceInput
from vosa.counting import GeometricCounter
from vosa.joystick import HumanCommand
from vosa.perception import perceive
from vosa.synthetic import Cylinder, DepthModel, TableScene, level_pose, render

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"
AUTHORS_OFFSET = (0.025, -0.01, 0.0)
SHIPPED_LINE = "intent_offset_m = [0.025, 0.0, 0.0]"


def variant(tmp_path: Path, old: str, new: str, name: str = "paper.toml") -> Path:
    target = tmp_path / "protocols"
    shutil.copytree(PROTOCOLS, target)
    text = (target / name).read_text()
    assert old in text, f"{old!r} not in {name}"
    path = target / "variant.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_the_shipped_protocols_use_the_x_of_the_authors_offset() -> None:
    # The authors' (0.025, -0.01, 0): its x makes up for front-face centroids; its y is left out (see paper.toml).
    for name in ("paper.toml", "pilot-short.toml"):
        protocol = load_protocol(PROTOCOLS / name)
        assert protocol.perception.intent_offset_m == (AUTHORS_OFFSET[0], 0.0, 0.0)
        assert protocol.perception_config().intent_offset_m == (AUTHORS_OFFSET[0], 0.0, 0.0)


def test_without_the_key_there_is_no_offset(tmp_path: Path) -> None:
    path = variant(tmp_path, SHIPPED_LINE, "")
    assert load_protocol(path).perception_config().intent_offset_m == (0.0, 0.0, 0.0)


def test_the_offset_reaches_vosas_goals_from_the_protocol_file(tmp_path: Path) -> None:
    path = variant(tmp_path, SHIPPED_LINE, "intent_offset_m = [0.03, -0.02, 0.01]")
    protocol = load_protocol(path)
    scene = protocol.task("pick_and_place").load_scene()
    policy = build_policy(protocol, "vosa", scene)
    assert policy.perception.intent_offset_m == (0.03, -0.02, 0.01)
    # The scene's crop and table height sit on top of the protocol's settings.
    assert policy.perception.workspace_min == tuple(float(v) for v in scene.perception_crop_min)
    assert policy.perception.workspace_max == tuple(float(v) for v in scene.perception_crop_max)

    # One frame of two cans, from a level camera, inside the scene's crop.
    lo, hi = np.asarray(scene.perception_crop_min), np.asarray(scene.perception_crop_max)
    centre = (lo + hi) / 2
    cans = (Cylinder((float(centre[0]), float(centre[1]) - 0.08), 0.033, 0.12),
            Cylinder((float(centre[0]), float(centre[1]) + 0.08), 0.033, 0.12))
    eye = (float(centre[0]) - 0.45, float(centre[1]), 0.145)
    frame = render(TableScene(objects=cans), INTRINSICS, level_pose(eye), depth_model=DepthModel.ideal())
    policy.reset()
    out = policy.step(AssistanceInput(time=0.0, ee_position=np.array([eye[0] + 0.1, eye[1], 0.09]),
                                      gripper_closed=False, homing=False, human=HumanCommand(), frame=frame))
    goals = out.diagnostics.goals
    raw = perceive(frame, dataclasses.replace(policy.perception, intent_offset_m=(0.0, 0.0, 0.0)),
                   GeometricCounter()).positions
    assert goals.shape == (2, 3)
    assert np.allclose(goals - raw, (0.03, -0.02, 0.01))


@pytest.mark.parametrize(
    ("new", "expected"),
    [
        ("intent_offset_m = [0.025, -0.01]", "a list of 3 numbers"),
        ('intent_offset_m = "0.025, -0.01, 0"', "a list of 3 numbers"),
        ("intent_offset_m = [0.025, true, 0.0]", "a list of 3 numbers"),
        ("intent_offset_m = [25, -10, 0]", "within 0.2 of 0"),
        ("intent_offset_m = [0.025, -0.01, 0.0]\nintent_ofset = 1", "unknown key"),
    ],
)
def test_a_bad_offset_names_file_key_and_expectation(tmp_path: Path, new: str, expected: str) -> None:
    path = variant(tmp_path, SHIPPED_LINE, new)
    with pytest.raises(ConfigError) as info:
        load_protocol(path)
    message = str(info.value)
    assert "\n" not in message and "variant.toml" in message and expected in message
    assert info.value.key.startswith("perception.")
    assert "intent_of" in info.value.key
