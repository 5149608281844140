"""``vosa-study snapshot``: a PNG for every scene, marks where the intents are, one-line errors."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from study.commands.snapshot import render_snapshot, write_png
from study.scenes import available_scenes, load_scene, scene_path
from study.worlds.pybullet_world import PyBulletWorld


@pytest.fixture(scope="module")
def world():
    w = PyBulletWorld(renderer="tiny")
    yield w
    w.close()


@pytest.mark.parametrize("name", available_scenes())
def test_world_snapshot_png_for_every_scene(world, tmp_path, name):
    scene = load_scene(scene_path(name))
    image, summary = render_snapshot(world, scene)
    out = tmp_path / f"{name}.png"
    write_png(image, out)
    assert out.stat().st_size > 10_000
    back = cv2.imread(str(out))
    assert back.shape == image.shape and back.shape[1] == 1280
    assert name in summary and "SAG oracle" in summary
    # The marks are drawn: the oracle's magenta appears in the image.
    magenta = (image[:, :, 0] > 200) & (image[:, :, 1] < 60) & (image[:, :, 2] > 180)
    assert magenta.sum() > 20
    assert not list(tmp_path.glob(".snapshot_*"))


def _run_cli(monkeypatch, *args: str) -> int:
    from study import cli

    monkeypatch.setattr(sys, "argv", ["vosa-study", "snapshot", *args])
    with pytest.raises(SystemExit) as info:
        cli.main()
    return int(info.value.code or 0)


def test_world_snapshot_cli_writes_and_rejects(monkeypatch, tmp_path, capsys):
    out = tmp_path / "deceptive.png"
    assert _run_cli(monkeypatch, "--task", "deceptive_grasping", "--out", str(out)) == 0
    assert out.stat().st_size > 10_000
    assert "VOSA 3 intents" in capsys.readouterr().out
    assert _run_cli(monkeypatch, "--task", "nope", "--out", str(tmp_path / "n.png")) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "pick_and_place" in err and len(err.strip().splitlines()) == 1
    assert _run_cli(monkeypatch, "--task", "shelving", "--out", str(tmp_path / "n.jpg")) == 2
    assert _run_cli(monkeypatch, "--task", "shelving", "--out", str(tmp_path / "no" / "n.png")) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert _run_cli(monkeypatch, "--task", "x", "--scene", str(bad), "--out", str(tmp_path / "b.png")) == 2
    assert str(bad) in capsys.readouterr().err
    assert not (tmp_path / "n.png").exists() and not (tmp_path / "b.png").exists()


def test_world_snapshot_projection_lands_on_the_object(world):
    # The wrist view's marks are where the objects are: the pixel under a projected object centre shows it.
    from study.worlds.sim_render import project_points

    scene = load_scene(scene_path("practice_teleop_grasp"))
    world.reset(scene, seed=0)
    frame = world.render_wrist()
    top = np.array([[*scene.object("soup_can").position, 0.099]])
    u, v = project_points(frame.base_T_camera, frame.intrinsics, top)[0]
    assert frame.segmentation[round(float(v)), round(float(u))] == world._bodies["soup_can"].uid


def test_world_snapshot_with_a_protocol_perceives_with_its_intent_offset(monkeypatch, tmp_path):
    """With --protocol, VOSA's marks are where a session would perceive them: the protocol's intent offset is
    applied (without it the markers sat 2.5 cm short, on the front faces)."""
    from pathlib import Path

    import study.commands.snapshot as snapshot

    seen = {}
    real = snapshot.render_snapshot

    def spy(world, scene, seed=0, perception=None):
        seen["offset"] = None if perception is None else tuple(perception.intent_offset_m)
        return real(world, scene, seed=seed, perception=perception)

    monkeypatch.setattr(snapshot, "render_snapshot", spy)
    paper = Path(__file__).resolve().parents[2] / "protocols" / "paper.toml"
    out = tmp_path / "pick.png"
    assert _run_cli(monkeypatch, "--task", "pick_and_place", "--protocol", str(paper), "--out", str(out)) == 0
    assert seen["offset"] == pytest.approx((0.025, 0.0, 0.0))
    assert out.stat().st_size > 10_000
