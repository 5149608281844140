"""The participant's view, rendered off screen (EGL; no display): framing, coverage, the mirror's fidelity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.errors import ConfigError
from study.protocol import Viewer, load_protocol
from study.scenes import load_scene, scene_path
from study.screen.hud import view_size
from study.screen.mirror import MirrorScene, interpolate_poses, part_poses, visual_parts
from study.screen.view import WORK_REGION_MAX, WORK_REGION_MIN, scene_fraction, task_bodies, viewer_camera
from study.worlds.base import WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_render import connect, disconnect, p, project_points, render
from tests.screen.frames import window_scene_fraction

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"
VIEW = view_size(Viewer().width, Viewer().height, Viewer().inset != "none")


def test_the_default_viewer_frames_the_whole_work_region():
    # Every corner of the region the gripper works in (its start, objects, placements, fixtures) is in the main
    # view, and the region spans most of it: a view from 5 m away (PyBullet's default) fails both.
    pose, intr = viewer_camera(Viewer(), *VIEW)
    lo, hi = WORK_REGION_MIN, WORK_REGION_MAX
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    px = project_points(pose, intr, corners)
    assert not np.isnan(px).any()
    assert np.all(px >= 0) and np.all(px[:, 0] <= VIEW[0]) and np.all(px[:, 1] <= VIEW[1])
    span = (px.max(axis=0) - px.min(axis=0)) / np.array(VIEW)
    assert span[0] > 0.6 and span[1] > 0.6, span


@pytest.fixture(scope="module")
def world():
    with PyBulletWorld(renderer="auto") as w:
        yield w


@pytest.mark.parametrize("name", ["pick_and_place", "shelving", "deceptive_grasping"])
def test_the_scene_covers_a_quarter_of_the_participants_view(world, name):
    scene = load_scene(scene_path(name))
    world.reset(scene)
    pose, intr = viewer_camera(Viewer(), *VIEW)
    seg = world.render_view(pose, intr).segmentation
    bodies = task_bodies(world.client)
    fraction = scene_fraction(seg, bodies)
    assert fraction >= 0.25, f"{name}: the task covers {fraction:.0%} of the view"
    # The arm, the table and every object and fixture are in sight, the arm by more than a sliver.
    assert len(bodies) >= 2 + len(scene.fixtures) + sum(o.present for o in scene.objects)
    for uid in bodies:
        assert np.any(seg == uid), f"{name}: body {uid} ({p.getBodyInfo(uid, physicsClientId=world.client)}) unseen"
    assert np.mean(seg == world.robot) > 0.01


def test_the_mirror_renders_what_the_simulation_renders(world):
    world.reset(load_scene(scene_path("pick_and_place")))
    for _ in range(15):
        world.step(WorldCommand(velocity=np.array([0.04, -0.03, -0.02])))
    parts = visual_parts(world.client)
    # Both with TinyRenderer: a second EGL plugin in one process takes the first one's context away (the
    # window's mirror has a process of its own).
    pose, intr = viewer_camera(Viewer(), 320, 200)
    original = render(world.client, pose, intr, p.ER_TINY_RENDERER, near=0.05, far=8.0)
    mirror_client = connect(p.DIRECT)
    try:
        mirror = MirrorScene(mirror_client)
        mirror.build(parts)
        mirror.set_poses(part_poses(world.client, parts))
        copy = render(mirror_client, pose, intr, p.ER_TINY_RENDERER, near=0.05, far=8.0)
    finally:
        disconnect(mirror_client)
    a, b = original.segmentation >= 0, copy.segmentation >= 0
    assert a.mean() > 0.25 and (a & b).sum() / (a | b).sum() > 0.99
    # Colours too: the mirror's pixels are as red, green and blue as the original's where both show a body.
    both = a & b
    ratio = copy.rgb[both].mean(axis=0) / np.maximum(original.rgb[both].mean(axis=0), 1)
    assert np.ptp(ratio) < 0.1, ratio


def test_poses_are_interpolated_between_ticks():
    before = np.array([[0.0, 0.0, 0.0, 0, 0, 0, 1]], dtype=np.float32)
    turned = np.array([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # 90 degrees about z
    after = np.array([[0.2, -0.1, 0.4, *turned]], dtype=np.float32)
    half = interpolate_poses(before, after, 0.5)
    assert half[0, :3] == pytest.approx([0.1, -0.05, 0.2])
    angle = 2 * np.degrees(np.arccos(half[0, 6]))
    assert angle == pytest.approx(45.0, abs=0.5)
    assert interpolate_poses(before, after, 2.0)[0] == pytest.approx(after[0])  # clamped: never beyond the tick


def _viewer_variant(tmp_path: Path, block: str) -> Path:
    text = (PROTOCOLS / "pilot-short.toml").read_text()
    start = text.index("[viewer]")
    end = text.index("[assistance]")
    path = tmp_path / "pilot-short.toml"
    path.write_text(text[:start] + block + "\n\n" + text[end:])
    (tmp_path / "scenes").symlink_to(PROTOCOLS / "scenes")
    return path


@pytest.mark.parametrize(
    ("block", "key", "expected"),
    [
        ("[viewer]\neye = [0.0, -1.0]", "viewer.eye", "a list of 3 numbers"),
        ('[viewer]\ntarget = [0.5, "a", 0.1]', "viewer.target", "a list of 3 numbers"),
        ("[viewer]\neye = [0.5, 0.1, 0.1]\ntarget = [0.5, 0.1, 0.1]", "viewer.target", "at least 0.05 m from eye"),
        ("[viewer]\neye = [0.5, 0.1, 1.0]\ntarget = [0.5, 0.1, 0.1]", "viewer.target", "not straight above"),
        ("[viewer]\nfov_deg = 170", "viewer.fov_deg", "<= 120"),
        ("[viewer]\nwidth = 20", "viewer.width", ">= 160"),
        ("[viewer]\nfullscreen = 1", "viewer.fullscreen", "true or false"),
        ("[viewer]\nfov = 40", "viewer.fov", "unknown key"),
    ],
)
def test_a_wrong_viewer_is_one_config_error(tmp_path, block, key, expected):
    path = _viewer_variant(tmp_path, block)
    with pytest.raises(ConfigError) as info:
        load_protocol(path)
    message = str(info.value)
    assert info.value.key == key and expected in message and "pilot-short.toml" in message and "\n" not in message


def test_a_viewer_table_is_read_and_defaults_fill_the_rest(tmp_path):
    path = _viewer_variant(tmp_path, "[viewer]\neye = [-0.5, 0.9, 0.8]\nfullscreen = true\ndisplay = 1")
    viewer = load_protocol(path).viewer
    assert viewer.eye == (-0.5, 0.9, 0.8) and viewer.fullscreen and viewer.display == 1
    assert viewer.target == Viewer().target and viewer.fov_deg == Viewer().fov_deg


def test_snapshot_writes_the_participants_window(tmp_path, monkeypatch):
    import cv2
    from typer.testing import CliRunner

    from study.cli import app
    from study.screen.hud import MODE_COLOURS, MODE_XY

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    out = tmp_path / "participant.png"
    args = ["snapshot", "--task", "pick_and_place", "--protocol", str(PROTOCOLS / "paper.toml"), "--participant-view"]
    result = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    image = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    viewer = load_protocol(PROTOCOLS / "paper.toml").viewer
    assert image.shape == (viewer.height, viewer.width, 3)
    assert np.all(image == np.array(MODE_COLOURS[MODE_XY]), axis=-1).sum() > 10_000  # the mode, in its colour
    assert window_scene_fraction(image) >= 0.25  # the view below the band shows the scene
