"""Each arrow key moves the gripper the key's way on the participant's main view: the keys go through the
real loop (``KeyboardDevice`` on window key events, the protocol's mapping, Teleop, the simulation), and the
gripper's motion is projected through the main view's camera; within 45 degrees of the key's direction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.inputs.keyboard import KeyboardDevice, KeyEvent
from study.protocol import Viewer, load_protocol
from study.scenes import load_scene, scene_path
from study.screen.hud import view_size
from study.screen.view import viewer_camera
from study.session import protocol_mapper
from study.trial import run_attempt
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_render import project_points
from vosa.assistance import make_policy

pytestmark = pytest.mark.slow
PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"
# The key's direction on the screen (x right, y down) in each mode; left and right do nothing in the z mode.
SCREEN = {"up": (0.0, -1.0), "down": (0.0, 1.0), "left": (-1.0, 0.0), "right": (1.0, 0.0)}
CASES = [("xy", key) for key in SCREEN] + [("z", "up"), ("z", "down")]
HELD_TICKS = 10


class _Schedule:
    """A window that sends its events at the given calls of ``key_events`` (the device calls it once when it
    opens and once a read)."""

    def __init__(self, events: dict[int, list[KeyEvent]]) -> None:
        self.events = events
        self.calls = 0

    def key_events(self) -> list[KeyEvent]:
        out = self.events.get(self.calls, [])
        self.calls += 1
        return out


def _motion(world: PyBulletWorld, mode: str, key: str) -> np.ndarray:
    """(2, 3) m: the gripper before and after ``key`` was held for ``HELD_TICKS`` ticks (after B for z)."""
    protocol = load_protocol(PROTOCOLS / "paper.toml")
    first = 4 if mode == "z" else 1
    events = {first: [KeyEvent(key, True)], first + HELD_TICKS: [KeyEvent(key, False)]}
    if mode == "z":
        # B at the second read: the mapper switches on a press it saw released before.
        events[2] = [KeyEvent("b", True), KeyEvent("b", False)]
    rows: list[np.ndarray] = []
    ticks = [0]

    def stop() -> tuple[str, str] | None:
        ticks[0] += 1
        return ("aborted", "measured") if ticks[0] > first + HELD_TICKS + 2 else None

    with KeyboardDevice(window=_Schedule(events), speed_m_s=protocol.speed_m_s) as device:
        run_attempt(world, device, make_policy("teleop"), load_scene(scene_path("practice_teleop_grasp")),
                    control_rate_hz=protocol.control_rate_hz, perception_rate_hz=protocol.perception_rate_hz,
                    time_limit_s=30, on_sample=lambda row: rows.append(np.array(row["ee_position"])),
                    on_intents=lambda t, s: None, should_stop=stop, mapper=protocol_mapper(protocol))  # fmt: skip
    return np.stack([rows[first], rows[-1]])


@pytest.fixture(scope="module")
def world():
    with PyBulletWorld() as w:
        yield w


@pytest.mark.parametrize(("mode", "key"), CASES)
def test_each_arrow_key_moves_the_gripper_its_way_on_the_main_view(world, mode, key):
    viewer = load_protocol(PROTOCOLS / "paper.toml").viewer
    pose, intr = viewer_camera(viewer, *view_size(viewer.width, viewer.height, viewer.inset != "none"))
    start, end = _motion(world, mode, key)
    assert np.linalg.norm(end - start) > 0.03, (start, end)  # about 5 cm at 5 cm/s for 1 s
    axis = 2 if mode == "z" else (0 if key in ("up", "down") else 1)
    assert abs(end - start)[axis] > 0.9 * np.linalg.norm(end - start), (start, end)  # along the key's own axis
    a, b = project_points(pose, intr, np.stack([start, end]))
    on_screen = (b - a) / np.linalg.norm(b - a)
    angle = np.degrees(np.arccos(np.clip(on_screen @ np.array(SCREEN[key]), -1.0, 1.0)))
    assert angle <= 45.0, f"{mode} {key}: {angle:.0f} degrees off on the screen ({start} -> {end})"


@pytest.mark.parametrize("name", ["practice_teleop_grasp", "pick_and_place", "deceptive_grasping", "shelving"])
def test_forward_left_and_up_keep_their_screen_directions_at_every_object(name):
    # At each object, where the grasp is judged: forward (+x) up the screen, left (+y) left, up (+z) up.
    viewer = Viewer()
    pose, intr = viewer_camera(viewer, *view_size(viewer.width, viewer.height, True))
    scene = load_scene(scene_path(name))
    for obj in scene.objects:
        centre = np.array([*obj.position[:2], obj.size[2] / 2.0])
        for direction, expected in (((1, 0, 0), (0, -1)), ((0, 1, 0), (-1, 0)), ((0, 0, 1), (0, -1))):
            a, b = project_points(pose, intr, np.stack([centre, centre + 0.02 * np.array(direction)]))
            cos = (b - a) @ np.array(expected) / np.linalg.norm(b - a)
            assert np.degrees(np.arccos(cos)) <= 45.0, (name, obj.name, direction)
