"""Protocol files (design 3.1): the shipped protocols load; every mistake is one ConfigError naming file and key."""

from __future__ import annotations

import shutil

import pytest

from study.errors import ConfigError
from study.protocol import load_protocol, parse_protocol, questionnaire_from_text

from .conftest import PROTOCOLS

SHIPPED = sorted(PROTOCOLS.glob("*.toml"))


def test_both_protocols_ship():
    assert {p.name for p in SHIPPED} >= {"paper.toml", "pilot-short.toml"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_protocol_loads_with_its_scenes(path):
    p = load_protocol(path)
    assert p.study_id.isalnum()
    assert len(p.hash) == 64
    assert all(t.scene_path.is_file() for t in (*p.tasks, *p.practice))
    # Every scene parses with the scene module (its own validation), not only exists.
    assert set(p.load_scenes()) == {t.scene for t in (*p.tasks, *p.practice)}


def test_paper_protocol_is_the_papers_study():
    p = load_protocol(PROTOCOLS / "paper.toml")
    assert p.task_names == ("pick_and_place", "deceptive_grasping", "shelving")
    assert [(t.name, t.kind) for t in p.treatments] == [("teleop", "teleop"), ("sag", "sag"), ("vosa", "vosa")]
    assert [t.auto_return for t in p.treatments] == [False, True, True]
    assert [(x.scene, x.treatment) for x in p.practice] == [
        ("scenes/practice_teleop_grasp.toml", "teleop"),
        ("scenes/practice_sag_grasp.toml", "sag"),
        ("scenes/practice_sag_wrong_oracle.toml", "sag"),
        ("scenes/practice_guide_past_wrong.toml", "sag"),
    ]
    assert p.questionnaire.item_ids == ("recognition", "control", "speed", "helpfulness", "trust", "frustration",
                                        "collaboration")
    # Table I's column titles: the paper's where the protocol gives one, else the id capitalised.
    assert [i.label for i in p.questionnaire.items] == ["Recognition", "Control", "Speed", "Help", "Trust",
                                                        "Frustration", "Future Collab."]
    assert (p.questionnaire.scale_min, p.questionnaire.scale_max) == (1, 7)
    assert [i.higher_is_better for i in p.questionnaire.items] == [True] * 5 + [False, True]
    assert all(len(i.anchors) == 2 for i in p.questionnaire.items)
    assert p.preference.options == ("I", "II", "III", "none")
    assert p.design.kind == "williams" and len(p.design_rows()) == 6
    assert (p.planned_n, p.control_rate_hz, p.speed_m_s, p.perception_rate_hz) == (18, 10, 0.05, 2)
    assert p.camera_resolution == (320, 240)
    a = p.assistance
    assert (a.w1, a.w2, a.alpha_function, dict(a.alpha_params), a.alpha_max) == (
        0.3, 0.7, "piecewise", {"low": 0.4, "high": 0.7}, 0.8
    )
    assert a.idle_takeover and a.normalise_input and p.counter.kind == "geometric"


def test_assistance_config_matches_vosa_assistance():
    pytest.importorskip("vosa.assistance")
    p = load_protocol(PROTOCOLS / "paper.toml")
    sag = p.assistance_config("sag")
    assert (sag.speed_m_s, sag.w1, sag.w2, sag.alpha_max, sag.alpha_function) == (0.05, 0.3, 0.7, 0.8, "piecewise")
    assert dict(sag.alpha_params) == {"low": 0.4, "high": 0.7}
    assert sag.auto_return is True and sag.teleop_auto_return is False
    assert sag.perception_rate_hz == 2 and sag.idle_takeover is True


def test_the_authors_variants_reach_the_assistance(edit_protocol):
    """The authors' deceptive-grasping clip of c at 0.8 and their stop of intent updates away from the sensing
    pose are protocol settings; by default neither applies."""
    pytest.importorskip("vosa.assistance")
    default = load_protocol(PROTOCOLS / "paper.toml").assistance_config("vosa")
    assert default.confidence_clip == (0.0, 1.0) and default.sensing_radius_m is None
    variant = load_protocol(edit_protocol("paper.toml", "alpha_max = 0.8",
                                          "alpha_max = 0.8\nconfidence_max = 0.8\nsensing_radius_m = 0.15"))
    config = variant.assistance_config("vosa")
    assert config.confidence_clip == (0.0, 0.8) and config.sensing_radius_m == 0.15


def _with_assistance(proto_dir, lines: str):
    """paper.toml with its [assistance] table's keys replaced by ``lines``, written as variant.toml."""
    text = (proto_dir / "paper.toml").read_text()
    start = text.index("[assistance]")
    end = text.index("\n[", start + 1)
    path = proto_dir / "variant.toml"
    path.write_text(text[:start] + "[assistance]\n" + lines + "\n" + text[end:])
    return path


def test_every_assistance_key_reaches_the_assistance_config_of_vosas_own_type(proto_dir):
    """Each [assistance] value, none of them the default, arrives in vosa's AssistanceConfig (built directly:
    nothing is filtered, so a key the config lost would fail here and in the type checker)."""
    from vosa.assistance import AssistanceConfig

    path = _with_assistance(proto_dir, "w1 = 0.25\nw2 = 0.75\nalpha_function = \"sigmoid\"\nalpha_midpoint = 0.35\n"
                            "alpha_steepness = 9.0\nalpha_max = 0.6\nidle_takeover = false\nnormalise_input = false\n"
                            "confidence_max = 0.8\nsensing_radius_m = 0.15")
    p = load_protocol(path)
    config = p.assistance_config("vosa")
    assert type(config) is AssistanceConfig
    assert (config.w1, config.w2, config.alpha_function, dict(config.alpha_params), config.alpha_max) == (
        0.25, 0.75, "sigmoid", {"midpoint": 0.35, "steepness": 9.0}, 0.6)
    assert (config.idle_takeover, config.confidence_clip, config.sensing_radius_m) == (False, (0.0, 0.8), 0.15)
    assert p.assistance.normalise_input is False  # the gamepad's setting (study.session), not the config's


def test_an_absent_assistance_table_gives_vosas_defaults(proto_dir):
    from vosa.arbitration import ALPHA_MAX, DEFAULT_ALPHA_FUNCTION, default_alpha_params
    from vosa.assistance import AssistanceConfig

    config = load_protocol(_with_assistance(proto_dir, "")).assistance_config("sag")
    default = AssistanceConfig()
    assert (config.w1, config.w2, config.alpha_function, config.alpha_max, config.idle_takeover) == (
        default.w1, default.w2, DEFAULT_ALPHA_FUNCTION, ALPHA_MAX, default.idle_takeover)
    assert dict(config.alpha_params) == default_alpha_params()


@pytest.mark.parametrize(("lines", "key", "expected"), [
    ("alpha_maxx = 0.8", "assistance.alpha_maxx", "did you mean alpha_max?); the keys of this table: alpha_function"),
    ('alpha_function = "sigmoid"\nalpha_low = 0.4', "assistance.alpha_low",
     'no alpha_low for alpha_function = "sigmoid" (its parameters: alpha_midpoint, alpha_steepness)'),
    ("alpha_midpoint = 0.5", "assistance.alpha_midpoint", "(its parameters: alpha_low, alpha_high)"),
    ('alpha_function = "sigmoid"\nalpha_steepness = 0', "assistance.alpha_steepness", "expected a number > 0"),
    ('alpha_function = "ramp"', "assistance.alpha_function", '"piecewise" or "linear" or "sigmoid"'),
    ("alpha_low = 1.2", "assistance.alpha_low", "expected a number >= 0 and <= 1"),
])
def test_assistance_keys_are_exactly_the_declared_ones(proto_dir, lines, key, expected):
    err = _error(_with_assistance(proto_dir, lines))
    assert err.key == key and expected in str(err)


def test_thirty_hz_validates(edit_protocol):
    p = load_protocol(edit_protocol("paper.toml", "control_rate_hz = 10", "control_rate_hz = 30"))
    assert p.control_rate_hz == 30


def _error(path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_protocol(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path.relative_to(path.parents[0]))) or str(path.name) in message
    return info.value


@pytest.mark.parametrize(
    ("old", "new", "key", "expected"),
    [
        ("time_limit_s = 420", 'time_limit_s = "ten"', "tasks.shelving.time_limit_s", "a number > 0"),
        ("time_limit_s = 420", "time_limit_s = -5", "tasks.shelving.time_limit_s", "a number > 0"),
        ("speed_m_s = 0.05", "speeed_m_s = 0.05", "speeed_m_s", "unknown key"),
        ("alpha_max = 0.8", "alpha_max = 0.8\nalpah_min = 0.1", "assistance.alpah_min", "unknown key"),
        ('kind = "geometric"', 'kind = "oracle"', "counter.kind", "never a real study"),
        ('kind = "geometric"', 'kind = "yolo"', "counter.weights", "weights file"),
        ('kind = "williams"', 'kind = "balanced"', "design.kind", '"williams" or "latin"'),
        ('kind = "williams"', 'kind = "random"', "design.seed", "the key is missing"),
        ('kind = "williams"', 'kind = "fixed"\norder = ["sag", "vosa"]', "design.order", "each of the treatments"),
        ('better = "lower"', 'better = "less"', "questionnaire.items.frustration.better", '"higher" or "lower"'),
        ('label = "Help"', "label = 3", "questionnaire.items.helpfulness.label", "a string"),
        ('label = "Help"', f'label = "{"H" * 41}"', "questionnaire.items.helpfulness.label", "at most 40"),
        ('label = "Help"', 'lable = "Help"', "questionnaire.items.helpfulness.lable", "did you mean label"),
        ('options = ["I", "II", "III", "none"]', 'options = ["A", "B", "C"]', "preference.options", "blinded label"),
        ('treatment = "teleop"', 'treatment = "manual"', "practice.teleop_grasp.treatment", '"teleop" or "sag"'),
        ("planned_n = 18", "planned_n = 18.5", "planned_n", "an integer >= 1"),
        ("idle_takeover = true", 'idle_takeover = "yes"', "assistance.idle_takeover", "true or false"),
        ('study_id = "vosapaper"', 'study_id = "vosa paper!"', "study_id", "letters and digits only"),
        ("perception_rate_hz = 2", "perception_rate_hz = 50", "perception_rate_hz", "<= 10"),
        ("alpha_high = 0.7", "alpha_high = 0.3", "assistance.alpha_high", "> alpha_low"),
        ("alpha_max = 0.8", "alpha_max = 0.8\nsensing_radius_m = -0.1", "assistance.sensing_radius_m", "> 0"),
        ("alpha_max = 0.8", "alpha_max = 0.8\nconfidence_max = 1.5", "assistance.confidence_max", "<= 1"),
    ],
)
def test_a_mistake_names_file_key_and_expectation(edit_protocol, old, new, key, expected):
    err = _error(edit_protocol("paper.toml", old, new))
    assert err.key == key
    assert expected in str(err)
    assert "variant.toml" in str(err)


def test_the_questionnaire_alone_is_read_by_the_rules_of_the_whole_protocol():
    text = (PROTOCOLS / "paper.toml").read_text()
    assert questionnaire_from_text(text, "paper.toml") == load_protocol(PROTOCOLS / "paper.toml").questionnaire
    # The rest of the protocol is not needed (scenes, assistance): a stored protocol of another version reads.
    q = questionnaire_from_text('[questionnaire]\nscale_max = 5\n[questionnaire.items.workload]\ntext = "How hard?"\n'
                                'anchors = ["Easy", "Hard"]\nbetter = "lower"\n', "old.toml")
    assert (q.item_ids, q.scale_max, q.items[0].higher_is_better, q.items[0].label) == (("workload",), 5, False,
                                                                                        "Workload")
    with pytest.raises(ConfigError) as err:
        questionnaire_from_text('[questionnaire]\n[questionnaire.items.x]\ntext = "?"\nanchors = ["a"]\n'
                                'better = "higher"\n', "old.toml")
    assert err.value.key == "questionnaire.items.x.anchors" and "old.toml" in str(err.value)


def test_missing_scene_file_names_the_key(edit_protocol):
    err = _error(edit_protocol("paper.toml", "scenes/shelving.toml", "scenes/shelf.toml"))
    assert err.key == "tasks.shelving.scene"
    assert "scenes/shelf.toml" in str(err)


def test_missing_required_table_and_key(edit_protocol):
    err = _error(edit_protocol("paper.toml", 'title = "Vision-only', 'titel = "Vision-only'))
    assert err.key in ("title", "titel")
    err = _error(edit_protocol("paper.toml", "[preference]", "[preferences]"))
    assert err.key in ("preference", "preferences")


def test_malformed_toml_is_one_line(edit_protocol):
    err = _error(edit_protocol("paper.toml", "planned_n = 18", "planned_n = = 18"))
    assert err.key == "(file)" and "valid TOML" in str(err)


def test_missing_file_and_non_utf8(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_protocol(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'title = "\xff\xfe"\n')
    with pytest.raises(ConfigError, match="UTF-8"):
        load_protocol(bad)


def test_hash_covers_scenes_and_survives_a_move(proto_dir, tmp_path):
    base = load_protocol(proto_dir / "paper.toml")
    moved = tmp_path / "elsewhere"
    shutil.copytree(proto_dir, moved)
    assert load_protocol(moved / "paper.toml").hash == base.hash
    scene = moved / "scenes" / "shelving.toml"
    scene.write_text(scene.read_text() + "\n# a comment changes the bytes\n")
    changed = load_protocol(moved / "paper.toml")
    assert changed.hash != base.hash
    assert [f.relpath for f in changed.files if f.role == "scene"][:3] == [
        "scenes/pick_and_place.toml", "scenes/deceptive_grasping.toml", "scenes/shelving.toml"
    ]


def test_parse_from_stored_text_reads_no_files(proto_dir, tmp_path):
    p = load_protocol(proto_dir / "paper.toml")
    again = parse_protocol(p.text, tmp_path / "gone" / "paper.toml", files=p.files)
    assert again.hash == p.hash and again.task_names == p.task_names


def test_step_keys_follow_the_allocation():
    p = load_protocol(PROTOCOLS / "pilot-short.toml")
    keys = p.step_keys({"pick_and_place": ("vosa", "teleop", "sag")})
    assert keys == [
        "practice/1",
        "task/pick_and_place/vosa/attempt",
        "task/pick_and_place/vosa/questionnaire",
        "task/pick_and_place/teleop/attempt",
        "task/pick_and_place/teleop/questionnaire",
        "task/pick_and_place/sag/attempt",
        "task/pick_and_place/sag/questionnaire",
        "task/pick_and_place/preference",
    ]


def test_yolo_weights_are_named_and_hashed_and_other_counters_take_none(edit_protocol, proto_dir):
    (proto_dir / "yolov5s.onnx").write_bytes(b"not a real model: only named and hashed here")
    p = load_protocol(edit_protocol("paper.toml", 'kind = "geometric"', 'kind = "yolo"\nweights = "yolov5s.onnx"'))
    assert p.counter.kind == "yolo" and p.counter.weights == (proto_dir / "yolov5s.onnx").resolve()
    assert [f.relpath for f in p.files if f.role == "weights"] == ["yolov5s.onnx"]
    err = _error(edit_protocol("paper.toml", 'kind = "geometric"', 'kind = "geometric"\nweights = "yolov5s.onnx"'))
    assert err.key == "counter.weights" and 'no weights unless kind = "yolo"' in str(err)
