"""The one TOML reader protocols and scenes share: every mistake one ConfigError naming file and dotted key."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from study.config_file import ConfigTable, parse_toml, read_toml
from study.errors import ConfigError

DOC = """
title = "A study"
planned_n = 12
rate_hz = 10
flag = true
offset_m = [0.025, -0.01, 0]
names = ["I", "II"]

[camera]
width = 320

[tasks.pick_and_place]
time_limit_s = 300

[tasks.shelving]
time_limit_s = 420

[[objects]]
name = "soup_can"

[[objects]]
name = "mustard"
position = [0.5, "x"]
"""


def table(text: str = DOC) -> ConfigTable:
    return ConfigTable("study.toml", parse_toml(text, "study.toml"))


def error(call) -> ConfigError:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError) as info:
        call()
    assert "\n" not in str(info.value) and str(info.value).startswith("study.toml: ")
    return info.value


def test_typed_values_and_defaults() -> None:
    t = table()
    assert t.string("title") == "A study" and t.integer("planned_n", low=1) == 12
    assert t.number("rate_hz", low=1, high=1000) == 10.0 and isinstance(t.number("rate_hz"), float)
    assert t.boolean("flag") is True and t.boolean("absent_flag", False) is False
    assert t.numbers("offset_m", 3) == (0.025, -0.01, 0.0)
    assert t.string_list("names") == ("I", "II") and t.string_list("absent", required=False) is None
    assert t.number("absent_number", 2.5) == 2.5 and t.text("absent_text") == ""
    assert t.table("camera").integer("width", 640, 16, 4096) == 320
    assert t.table("viewer", required=False).integer("width", 960) == 960  # an absent table: its defaults
    assert [name for name, _ in t.named_tables("tasks")] == ["pick_and_place", "shelving"]
    objects = t.tables("objects")
    assert [o.string("name") for o in objects] == ["soup_can", "mustard"]


@pytest.mark.parametrize(("call", "key", "expected"), [
    (lambda t: t.number("rate_hz", low=20), "rate_hz", "expected a number >= 20, got 10"),
    (lambda t: t.number("rate_hz", low=10, low_open=True), "rate_hz", "expected a number > 10, got 10"),
    (lambda t: t.number("flag"), "flag", "expected a number, got True"),  # TOML true is no number
    (lambda t: t.integer("rate_hz", high=5), "rate_hz", "expected an integer <= 5, got 10"),
    (lambda t: t.integer("offset_m"), "offset_m", "expected an integer"),
    (lambda t: t.string("title", choices=("a", "b")), "title", 'expected "a" or "b", got \'A study\''),
    (lambda t: t.string("planned_n"), "planned_n", "expected a non-empty string, got 12"),
    (lambda t: t.boolean("title"), "title", "expected true or false"),
    (lambda t: t.numbers("offset_m", 2), "offset_m", "expected a list of 2 numbers"),
    (lambda t: t.numbers("offset_m", 3, positive=True), "offset_m", "expected a list of 3 positive numbers"),
    (lambda t: t.tables("objects")[1].numbers("position", 2), "objects[1].position", "a list of 2 numbers"),
    (lambda t: t.table("tasks").table("shelving").number("time_limit_s", high=400),
     "tasks.shelving.time_limit_s", "expected a number <= 400, got 420"),
    (lambda t: t.table("title"), "title", "expected a table"),
    (lambda t: t.number("speed_m_s"), "speed_m_s", "expected a number (the key is missing)"),
    (lambda t: t.name_of("title", {"x"}, "an object"), "title", "the name of an object in this scene"),
])
def test_each_mistake_names_the_dotted_key_and_what_was_expected(call, key: str, expected: str) -> None:  # type: ignore[no-untyped-def]
    err = error(lambda: call(table()))
    assert err.key == key and err.file == "study.toml"
    assert expected in str(err), str(err)


def test_unknown_keys_are_refused_with_a_suggestion_and_the_known_keys() -> None:
    t = ConfigTable("study.toml", parse_toml('w1 = 0.3\nalpha_maxx = 0.8\n', "study.toml"), "assistance.")
    t.number("w1", 0.3)
    t.number("alpha_max", 0.8)
    t.number("w2", 0.7)
    err = error(t.done)
    assert err.key == "assistance.alpha_maxx"
    assert "no such key" in str(err) and "did you mean alpha_max?" in str(err)
    assert str(err).endswith("the keys of this table: alpha_max, w1, w2")
    # A key without a near name gets no suggestion, still the known keys.
    t = ConfigTable("study.toml", {"colour_scheme": 3})
    t.string("name", "x")
    assert "did you mean" not in str(error(t.done)) and "the keys of this table: name" in str(error(t.done))


def test_a_missing_required_key_beside_its_typo_names_the_typo() -> None:
    t = table('speeed_m_s = 0.05\n')
    err = error(lambda: t.number("speed_m_s"))
    assert err.key == "speeed_m_s" and "did you mean speed_m_s?" in str(err)


def test_refuse_and_names() -> None:
    t = table('seed = 3\n[tasks."Pick and place"]\ntime_limit_s = 1\n')
    err = error(lambda: t.refuse("seed", "no seed for a williams design"))
    assert err.key == "seed" and "expected no seed for a williams design, got 3" in str(err)
    t.refuse("order", "never raised: the key is absent")
    err = error(lambda: t.named_tables("tasks"))
    assert err.key == "tasks.Pick and place" and "lower-case letters" in str(err)


def test_points_name_the_wrong_point() -> None:
    t = table('positions = [[0.5, 0.1, 0.1], [0.5, 0.2]]\n')
    err = error(lambda: t.points("positions", 3))
    assert err.key == "positions[1]"
    assert table('positions = [[0.5, 0.1, 0.1]]\n').points("positions", 3) == [(0.5, 0.1, 0.1)]


def test_files_syntax_and_encoding(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=re.escape("x.toml: (file): expected valid TOML")):
        parse_toml("a = = 1", "x.toml")
    with pytest.raises(ConfigError, match="TOML nested a few levels deep"):
        parse_toml("a = " + "[" * 100_000 + "]" * 100_000, "x.toml")
    with pytest.raises(ConfigError, match="expected an existing scene file, got 'no such file'"):
        read_toml(tmp_path / "nope.toml", "nope.toml", "scene")
    with pytest.raises(ConfigError, match="not a file"):
        read_toml(tmp_path, "folder", "protocol")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'title = "\xff"\n')
    with pytest.raises(ConfigError, match="UTF-8 text, got 'undecodable byte at offset 9'"):
        read_toml(bad, "bad.toml", "protocol")
    good = tmp_path / "good.toml"
    good.write_text('title = "ok"\n', encoding="utf-8")
    assert read_toml(good, "good.toml", "protocol") == 'title = "ok"\n'


def test_protocols_and_scenes_follow_the_same_rules(tmp_path: Path, edit_protocol) -> None:  # type: ignore[no-untyped-def]
    """A typo in a scene's table and in a protocol's table: the same refusal, suggestion and key list."""
    from study.protocol import load_protocol
    from study.scenes import load_scene, scene_path

    scene = tmp_path / "scene.toml"
    scene.write_text(scene_path("practice_teleop_grasp").read_text().replace("[table]\n", "[table]\ncolur = 1\n", 1))
    with pytest.raises(ConfigError) as info:
        load_scene(scene)
    assert info.value.key == "table.colur"
    assert str(info.value).endswith("expected no such key (unknown key; did you mean colour?); the keys of this "
                                    "table: centre, colour, height, size")
    with pytest.raises(ConfigError) as info:
        load_protocol(edit_protocol("paper.toml", "w2 = 0.7", "w2 = 0.7\nidle_takover = false"))
    assert info.value.key == "assistance.idle_takover"
    assert str(info.value).endswith(
        "the keys of this table: alpha_function, alpha_high, alpha_low, alpha_max, confidence_max, idle_takeover, "
        "normalise_input, sensing_radius_m, w1, w2")
    assert "expected no such key (unknown key; did you mean idle_takeover?)" in str(info.value)
