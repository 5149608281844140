"""Issue 24, items 8 and 10: scenes no attempt could succeed in, and protocols that could never be analysed or
enrolled, are refused at ``init`` (and in every sweep cell) in one line naming the key, before any session."""

from __future__ import annotations

from pathlib import Path

import pytest

from study.errors import ConfigError
from study.scenes import load_scene_text
from tests.hardening.conftest import REPO
from tests.hardening.support import one_line

PICK_AND_PLACE = (REPO / "protocols" / "scenes" / "pick_and_place.toml").read_text(encoding="utf-8")
ROOMMATE = '\n[[roommate]]\ntime_s = 5.0\naction = "move"\nobject = "soup_can"\nposition = [0.816, -0.312]\n'

SCENES = {
    "an object standing inside a pedestal": (
        "position = [0.627, 0.314]", "position = [0.57, 0.072]", "objects[0].position", "inside it"),
    "two objects at one spot": (
        "position = [0.606, 0.488]", "position = [0.627, 0.314]", "objects[1].position", "clear of object soup_can"),
    "a 1 cm table": ("size = [1.3, 1.6]", "size = [0.01, 0.01]", "table.size", "each side of the table"),
    "a mass of 1e30 kg": ("mass = 0.35", "mass = 1e30", "objects[0].mass", "the arm's payload"),
    "a 100 m fixture": ("size = [0.10, 0.10, 0.07]\nposition = [0.816", "size = [100.0, 0.10, 0.07]\nposition = [0.816",
                        "fixtures[1].size", "each side of a fixture"),
    "a fixture at (50, 50)": ("position = [0.816, -0.312]\ncolour", "position = [50.0, 50.0]\ncolour",
                              "fixtures[1].position", "inside the workspace"),
    "one object targeted twice": ('object = "sports_drink"\nplacement', 'object = "soup_can"\nplacement',
                                  "targets[1].object", "each object targeted once"),
    "the roommate putting an object into a fixture": ("[success]", ROOMMATE + "\n[success]", "roommate[0].position",
                                                      "clear of fixture pedestal_right"),
    "a complete oracle with no positions": ("positions = [[0.627, 0.314, 0.05], [0.606, 0.488, 0.05]]",
                                            "positions = []", "oracle.positions", "at least one position"),
}


@pytest.mark.parametrize("case", sorted(SCENES))
def test_an_impossible_scene_is_refused_naming_its_key(case):
    old, new, key, expected = SCENES[case]
    assert old in PICK_AND_PLACE
    with pytest.raises(ConfigError) as caught:
        load_scene_text(PICK_AND_PLACE.replace(old, new, 1), "pick_and_place.toml")
    assert caught.value.key == key
    assert expected in str(caught.value)


def test_init_refuses_a_protocol_whose_scene_is_impossible(run_cli, proto_dir, tmp_path):
    scene = proto_dir / "scenes" / "pick_and_place.toml"
    scene.write_text(PICK_AND_PLACE.replace("position = [0.627, 0.314]", "position = [0.57, 0.072]", 1))
    code, _, err = run_cli("init", str(proto_dir / "pilot-short.toml"), "--db", "s.db")
    assert code == 2
    assert "objects[0].position" in one_line(err) and "pedestal_front" in err
    assert not (tmp_path / "s.db").exists()


def test_a_sweep_shift_into_another_object_is_refused_before_anything_is_written(run_cli, tmp_path):
    sweep = tmp_path / "shift.toml"
    sweep.write_text(f'protocol = "{REPO / "protocols" / "pilot-short.toml"}"\nparticipants = 2\n\n[factors]\n'
                     '"scene.pick_and_place.sports_drink.dy" = [0.0, -0.174]\n')
    code, _, err = run_cli("sweep", str(sweep), "--out", "out")
    assert code == 2
    line = one_line(err)
    assert "factors.scene.pick_and_place.sports_drink.dy" in line and "clear of object soup_can" in line
    assert not (tmp_path / "out").exists()


PROTOCOLS = {
    "planned_n of 1e15": ("planned_n = 6 ", "planned_n = 1000000000000000 ", "planned_n"),
    "the vosa treatment renamed": ("[treatments.vosa]", "[treatments.full]", "rename full (kind vosa)"),
    "one treatment": ('[treatments.sag]\nkind = "sag"\n\n[treatments.vosa]\nkind = "vosa"\n', "",
                      "treatments named vosa and sag"),
    "a treatment named after another kind": ('[treatments.sag]\nkind = "sag"', '[treatments.sag]\nkind = "vosa"',
                                             "treatments.sag.kind"),
}


@pytest.mark.parametrize("case", sorted(PROTOCOLS))
def test_init_refuses_a_protocol_the_analysis_or_the_codes_could_not_use(run_cli, edit_protocol, tmp_path, case):
    old, new, expected = PROTOCOLS[case]
    protocol = edit_protocol("pilot-short.toml", old, new)
    if case == "one treatment":  # the design and its practice must then name the one treatment only
        text = protocol.read_text().replace('treatment = "sag"', 'treatment = "teleop"')
        protocol.write_text(text)
    code, _, err = run_cli("init", str(protocol), "--db", "s.db")
    assert code == 2
    assert expected in one_line(err)
    assert not (tmp_path / "s.db").exists()


def test_a_pilot_of_a_renamed_treatment_runs_no_session(run_cli, edit_protocol, tmp_path):
    protocol = edit_protocol("pilot-short.toml", "[treatments.vosa]", "[treatments.full]")
    code, _, err = run_cli("pilot", "--participants", "1", "--protocol", str(protocol), "--db", "p.db",
                           "--out", "p")
    assert code == 2 and "rename full (kind vosa)" in one_line(err)
    assert not Path(tmp_path / "p.db").exists()


def test_an_extra_arm_beside_the_analysed_treatments_is_accepted(edit_protocol):
    from study.protocol import load_protocol

    protocol = edit_protocol("pilot-short.toml", "[treatments.vosa]",
                             '[treatments.vosa_no_return]\nkind = "vosa"\nauto_return = false\n\n[treatments.vosa]')
    assert [t.name for t in load_protocol(protocol).treatments] == ["teleop", "sag", "vosa_no_return", "vosa"]
