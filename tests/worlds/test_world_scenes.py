"""Scene files: all seven load, lie on the authors' coordinates, are reachable with the gripper held level
from the authors' sensing pose (an unreachable one is refused in one line), and bad files say where."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.errors import ConfigError
from study.scenes import available_scenes, load_scene, scene_path
from study.worlds import gen3

SEVEN = {
    "pick_and_place",
    "deceptive_grasping",
    "shelving",
    "practice_teleop_grasp",
    "practice_sag_grasp",
    "practice_sag_wrong_oracle",
    "practice_guide_past_wrong",
}


def test_world_all_seven_scenes_load():
    assert set(available_scenes()) >= SEVEN
    for name in SEVEN:
        s = load_scene(scene_path(name))
        assert s.name == name
        assert s.practice == name.startswith("practice_")
        assert s.targets and s.objects
        assert s.oracle_goals.shape[1] == 3


def test_world_scene_contents_follow_the_spec():
    pp = load_scene(scene_path("pick_and_place"))
    assert {o.kind for o in pp.objects} == {"can", "bottle"}
    assert pp.oracle.kind == "complete" and len(pp.oracle_goals) == 2
    assert pp.has_placing and len(pp.placement_intents) == 2
    assert pp.success.rule == "all_on_placements"
    dg = load_scene(scene_path("deceptive_grasping"))
    assert dg.oracle.kind == "incomplete" and not dg.has_placing
    target = dg.object(dg.targets[0].object)
    # The oracle names only the decoys; the target lies behind (further in x) and between them (in y).
    assert all(np.linalg.norm(g[:2] - target.position) > 0.05 for g in dg.oracle_goals)
    decoys = [o for o in dg.objects if o.name != target.name]
    assert target.position[0] > max(d.position[0] for d in decoys)
    assert min(d.position[1] for d in decoys) < target.position[1] < max(d.position[1] for d in decoys)
    sh = load_scene(scene_path("shelving"))
    assert sh.oracle.kind == "inaccurate" and sh.success.rule == "all_on_slots"
    actions = [e.action for e in sh.roommate]
    assert "appear" in actions and "move" in actions
    can = pp.object("soup_can")
    assert can.size[0] == pytest.approx(0.066) and can.size[2] == pytest.approx(0.10)


def _xy(scene, names):
    return [scene.object(n).position.tolist() for n in names]


def test_world_scenes_lie_on_the_authors_coordinates():
    # The authors' task files (reference "Goals per task"), base frame, metres.
    pp = load_scene(scene_path("pick_and_place"))
    assert _xy(pp, ["soup_can", "sports_drink"]) == [[0.627, 0.314], [0.606, 0.488]]
    assert [f.position.tolist() for f in pp.fixtures] == [[0.57, 0.072], [0.816, -0.312]]
    assert pp.placement_intents.tolist() == [[0.57, 0.072, 0.107], [0.816, -0.312, 0.09]]
    assert pp.oracle_goals.tolist() == [[0.627, 0.314, 0.05], [0.606, 0.488, 0.05]]
    assert pp.placement_lift_m == 0.08
    dg = load_scene(scene_path("deceptive_grasping"))
    assert dg.oracle_goals.tolist() == [[0.613, 0.258, 0.116], [0.613, 0.482, 0.071]]
    sh = load_scene(scene_path("shelving"))
    assert sh.placement_intents.tolist() == [[0.912, -0.189, 0.26], [0.898, -0.029, 0.26]]
    assert sh.object("drink_a").position.tolist() == [0.814, 0.417]
    assert sh.oracle_goals.tolist() == [[0.814, 0.417, 0.07]] and sh.placement_lift_m == 0.257
    fam = load_scene(scene_path("practice_teleop_grasp"))
    assert fam.object("soup_can").position.tolist() == [0.644, 0.351]
    assert fam.oracle_goals.tolist() == [[0.644, 0.351, 0.075]]
    for name in SEVEN:
        s = load_scene(scene_path(name))
        # Every scene starts at the authors' reset angles; SAG's goals sit at the objects' mid-heights.
        np.testing.assert_array_equal(s.sensing_joints, gen3.GEN3_SENSING_Q)
        assert s.sensing_pose == pytest.approx([0.281, 0.397, 0.087], abs=2e-3)
        for o in s.objects:
            assert o.grasp_height == pytest.approx(o.height / 2.0)
        if s.oracle.kind == "complete":
            mids = np.array(sorted(o.grasp_point(s.table.height).tolist() for o in s.objects))
            np.testing.assert_allclose(np.array(sorted(s.oracle_goals.tolist())), mids, atol=1e-9)


@pytest.mark.parametrize("name", sorted(SEVEN))
def test_world_scene_reachable_with_the_gripper_level(name):
    s = load_scene(scene_path(name))
    th = s.table.height
    points = [s.sensing_pose, *s.oracle_goals]
    for o in s.objects:
        for p in [o.position] + [e.position for e in s.roommate if e.object == o.name]:
            g = o.grasp_point(th, p)
            # The grasp point, lifted 8 cm, and the front approach 10 cm short of it in x.
            points += [g, g + np.array([0, 0, 0.08]), g - np.array([0.10, 0, 0])]
    for pl in s.placements:
        points += [pl.position, pl.position + np.array([0, 0, 0.05])]
        if s.placement_lift_m is not None:
            for t in s.targets:
                if t.placement == pl.name:
                    lifted = th + s.object(t.object).grasp_height + s.placement_lift_m
                    points.append(np.array([pl.position[0], pl.position[1], lifted]))
    lower, upper = gen3.gen3_working_limits(s.sensing_joints)
    for pt in points:
        q = gen3.gen3_inverse_kinematics(np.asarray(pt, float), q0=s.sensing_joints)
        assert np.all(q >= lower) and np.all(q <= upper)


def test_world_unreachable_scene_is_refused_in_one_line(tmp_path):
    # The can moved 0.30 m beyond the level gripper's reach (about 0.9 m from the base axis at the table).
    text = _base_text().replace("position = [0.644, 0.351]", "position = [1.05, 0.45]", 1)
    text = text.replace("positions = [[0.644, 0.351, 0.075]]", "positions = [[0.5, 0.35, 0.075]]", 1)
    text = text.replace("max = [1.05, 0.80, 0.80]", "max = [1.30, 0.80, 0.80]", 1)
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    message = str(info.value)
    assert "\n" not in message
    assert info.value.key == "objects[0].position"
    assert message.startswith(f"{path}: objects[0].position: the grasp point of soup_can at (1.050, 0.450, 0.075) m")
    out = float(message.split(" m is ")[1].split(" m ")[0])
    assert 0.15 < out < 0.35
    # A placement goal out of reach is named the same way.
    text = scene_path("pick_and_place").read_text().replace(
        "position = [0.816, -0.312, 0.09]", "position = [0.816, -0.62, 0.09]", 1)
    with pytest.raises(ConfigError, match=r"placements\[1\]\.position: placement pedestal_right at .* out of reach"):
        load_scene(_write(tmp_path, text))


def test_world_sensing_pose_outside_the_joint_limits_is_refused(tmp_path):
    text = _base_text().replace("116.668, 90.08]", "160.0, 90.08]", 1)  # joint 6 beyond its 120.3 degrees
    with pytest.raises(ConfigError) as info:
        load_scene(_write(tmp_path, text))
    assert info.value.key == "sensing_pose.joints_deg" and "joint limits" in str(info.value)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def _base_text() -> str:
    return scene_path("practice_teleop_grasp").read_text()


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('kind = "can"', 'kind = "banana"', "objects[0].kind"),
        ("mass = 0.45", 'mass = "heavy"', "objects[0].mass"),
        ("mass = 0.45", "mass = -1.0", "objects[0].mass"),
        ("position = [0.644, 0.351]", "position = [0.44]", "objects[0].position"),
        ("position = [0.644, 0.351]", "position = [3.0, 0.26]", "objects[0].position"),
        ('rule = "grasp_and_lift"', 'rule = "teleport"', "success.rule"),
        ('object = "soup_can"\n\n[success]', 'object = "ghost"\n\n[success]', "targets[0].object"),
        ('kind = "complete"', 'kind = "perfect"', "oracle.kind"),
        ("time_limit_s = 120.0", "time_limit_s = 0", "time_limit_s"),
        ("[sensing_pose]", "colour_scheme = 3\n[sensing_pose]", "colour_scheme"),
        ("size = [0.066, 0.066, 0.15]", "size = [0.066, 0.05, 0.15]", "objects[0].size"),
        ("size = [0.066, 0.066, 0.15]", "size = [0.2, 0.2, 0.15]", "objects[0].size"),
        ("time_limit_s = 120.0", "time_limit_s = 120.0\nplacement_lift_m = -0.1", "placement_lift_m"),
        ("joints_deg = [287.87, ", "joints_deg = [", "sensing_pose.joints_deg"),
    ],
)
def test_world_bad_scene_names_file_and_key(tmp_path, old, new, key):
    text = _base_text()
    assert old in text
    path = _write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    assert info.value.file == str(path)
    assert info.value.key == key
    assert str(path) in str(info.value) and key in str(info.value)


def test_world_bad_scene_syntax_missing_and_roommate(tmp_path):
    with pytest.raises(ConfigError, match="valid TOML"):
        load_scene(_write(tmp_path, "name = [unclosed"))
    with pytest.raises(ConfigError, match="existing scene file"):
        load_scene(tmp_path / "nope.toml")
    text = _base_text().replace("[sensing_pose]", "", 1)
    with pytest.raises(ConfigError) as info:
        load_scene(_write(tmp_path, text))
    assert info.value.key in ("sensing_pose", "joints_deg")
    # An object that is not on the table at the start needs exactly one appear event.
    text = _base_text().replace("grasp_height = 0.075", "grasp_height = 0.075\npresent = false", 1)
    with pytest.raises(ConfigError) as info:
        load_scene(_write(tmp_path, text))
    assert info.value.key == "roommate"


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('fixture = "pedestal_front"', 'fixture = "ghost"', "placements[0].fixture"),
        ('object = "soup_can"\nplacement = "pedestal_right"', 'object = "soup_can"\nplacement = "ghost"',
         "targets[0].placement"),
    ],
)
def test_world_scene_names_must_refer_to_the_scene(tmp_path, old, new, key):
    text = scene_path("pick_and_place").read_text()
    assert old in text
    with pytest.raises(ConfigError, match=r"the name of a (fixture|placement) in this scene, got 'ghost'") as info:
        load_scene(_write(tmp_path, text.replace(old, new, 1)))
    assert info.value.key == key


def test_world_protocol_with_an_unreachable_scene_is_refused_by_init(tmp_path, monkeypatch, capsys):
    import shutil
    import sys

    from study import cli

    (tmp_path / "scenes").mkdir()
    for name in ("pick_and_place.toml", "practice_teleop_grasp.toml"):
        shutil.copy(scene_path(name.removesuffix(".toml")), tmp_path / "scenes" / name)
    protocol = tmp_path / "short.toml"
    shutil.copy(scene_path("pick_and_place").parents[1] / "pilot-short.toml", protocol)
    scene = tmp_path / "scenes" / "pick_and_place.toml"
    # The sports drink moved 0.5 m further from the robot: out of the level gripper's reach.
    scene.write_text(scene.read_text().replace("position = [0.606, 0.488]", "position = [1.0, 0.75]", 1))
    db = tmp_path / "study.db"
    monkeypatch.setattr(sys, "argv", ["vosa-study", "init", str(protocol), "--db", str(db)])
    with pytest.raises(SystemExit) as info:
        cli.main()
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "objects[1].position: the grasp point of sports_drink at (1.000, 0.750, 0.050) m is" in err
    assert "m out of reach" in err and str(scene) in err
    assert not db.exists()


@pytest.mark.parametrize("name", sorted(SEVEN))
def test_world_perception_crop_holds_the_objects_and_keeps_fixtures_and_room_out(name):
    from study.worlds import sim_scene

    s = load_scene(scene_path(name))
    lo, hi = s.perception_crop_min, s.perception_crop_max
    th = s.table.height
    for o in s.objects:  # every object, wherever it stands, is inside: VOSA must see it
        for xy in [o.position] + [e.position for e in s.roommate if e.object == o.name]:
            half = max(o.size[0], o.size[1]) / 2.0
            assert np.all(np.array([xy[0] - half, xy[1] - half]) >= lo[:2]), (o.name, xy)
            assert np.all(np.array([xy[0] + half, xy[1] + half]) <= hi[:2]), (o.name, xy)
            assert th + o.height <= hi[2]
    for f in s.fixtures:  # pedestals and the shelf are placement intents from the scene, never perceived
        f_lo = np.array([f.position[0] - f.size[0] / 2, f.position[1] - f.size[1] / 2, th])
        f_hi = np.array([f.position[0] + f.size[0] / 2, f.position[1] + f.size[1] / 2, th + f.size[2]])
        assert np.any(f_hi < lo) or np.any(f_lo > hi), f.name
    # The room's walls and floor lie outside every crop.
    assert hi[0] < sim_scene.ROOM_FRONT_X_M and lo[0] > sim_scene.ROOM_BACK_X_M
    assert hi[1] < sim_scene.ROOM_LEFT_Y_M and lo[1] > sim_scene.ROOM_RIGHT_Y_M
    assert lo[2] > th - sim_scene.ROOM_FLOOR_BELOW_TABLE_M
