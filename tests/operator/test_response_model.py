"""The response model as data (study.responses.ResponseModel): the hand-set model reproduces the answers of the
code before it (main 975ea7b) exactly, it round-trips through TOML, each bad [responses] table is refused in one
line naming the key, and the cut points move answers the way an ordered model's thresholds do."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from study.errors import ConfigError
from study.protocol import LikertItem, Questionnaire
from study.responses import (
    EVEN_CUT_POINTS,
    HAND_SET_RESPONSES,
    MODELLED_ITEMS,
    Features,
    ItemResponse,
    ResponseModel,
    answer_items,
    cut_position,
    draw_style,
    latent_scores,
)

PAPER_ITEMS = [("recognition", True), ("control", True), ("speed", True), ("helpfulness", True), ("trust", True),
               ("frustration", False), ("collaboration", True)]


def _questionnaire(items: list[tuple[str, bool]], low: int = 1, high: int = 7) -> Questionnaire:
    return Questionnaire(tuple(LikertItem(i, i, ("a", "b"), better) for i, better in items), low, high)


QUESTIONNAIRES = {
    "paper": _questionnaire(PAPER_ITEMS),
    "five": _questionnaire(PAPER_ITEMS, 1, 5),
    # An item the model does not know, on a 0-10 scale.
    "extra": _questionnaire([*PAPER_ITEMS[:3], ("workload", False), *PAPER_ITEMS[3:]], 0, 10),
}


def test_the_hand_set_model_gives_the_answers_of_the_code_before_it() -> None:
    # Computed with main 975ea7b's study.responses (draw_style, latent_scores, answer_items) for 12 random
    # Features, 4 seeds and 5 participants on three questionnaires.
    cases = json.loads(Path(__file__).with_name("hand_set_answers.json").read_text())
    assert len(cases) == 36
    for case in cases:
        # robot_share came later and weighs 0.0 in every hand-set item: any value gives the same answers.
        feat = Features(**case["features"], robot_share=0.7)
        style = draw_style(case["seed"], case["code"], HAND_SET_RESPONSES)
        latents = latent_scores(feat, HAND_SET_RESPONSES)
        got = answer_items(latents, style, QUESTIONNAIRES[case["questionnaire"]], case["key"], HAND_SET_RESPONSES)
        assert got == case["answers"], case


def test_the_hand_set_model_is_todays_weights_and_style() -> None:
    assert tuple(HAND_SET_RESPONSES.items) == MODELLED_ITEMS
    assert HAND_SET_RESPONSES.items["frustration"].weights["fight"] == 3.0
    assert HAND_SET_RESPONSES.items["collaboration"].combines == {"helpfulness": 0.4, "trust": 0.4,
                                                                  "frustration": -0.3}
    assert all(item.cut_points == EVEN_CUT_POINTS for item in HAND_SET_RESPONSES.items.values())
    assert (HAND_SET_RESPONSES.bias_sd, HAND_SET_RESPONSES.spread_log_sd, HAND_SET_RESPONSES.item_bias_sd,
            HAND_SET_RESPONSES.noise_sd) == (0.5, 0.2, 0.3, 0.6)
    # Collaboration expanded onto the features: 0.4 x helpfulness's fight weight (-1.0) + 0.4 x trust's (-1.5)
    # - 0.3 x frustration's (3.0).
    assert HAND_SET_RESPONSES.feature_weights("collaboration")["fight"] == pytest.approx(-1.9)


def _fitted_like() -> ResponseModel:
    items = dict(HAND_SET_RESPONSES.items)
    items["frustration"] = ItemResponse({"fight": 2.25, "log_time_ratio": 1.5}, {}, (3.1, 3.8, 4.4, 5.0, 5.7, 6.9))
    items["workload"] = ItemResponse({"stick_effort": 2.0}, {"frustration": 0.5}, EVEN_CUT_POINTS)
    return dataclasses.replace(HAND_SET_RESPONSES, items=items, bias_sd=0.7, noise_sd=0.45)


@pytest.mark.parametrize("model", [HAND_SET_RESPONSES, _fitted_like()])
def test_a_model_round_trips_through_a_toml_table(model: ResponseModel) -> None:
    text = tomli_w.dumps({"responses": model.to_mapping()})
    back = ResponseModel.from_mapping(tomllib.loads(text)["responses"], "pop.toml")
    assert back == model
    assert tuple(back.items) == tuple(model.items)  # the draw order too


def test_keys_left_out_keep_the_hand_set_values_and_new_items_come_last() -> None:
    model = ResponseModel.from_mapping({"bias_sd": 0.8, "items": {"trust": {"cut_points": [2, 3, 4, 5, 6, 6.8]},
                                                                  "joy": {"weights": {"fight": -1}}}}, "f.toml")
    assert model.bias_sd == 0.8 and model.noise_sd == 0.6
    assert model.items["trust"].weights == HAND_SET_RESPONSES.items["trust"].weights
    assert model.items["trust"].cut_points == (2.0, 3.0, 4.0, 5.0, 6.0, 6.8)
    assert tuple(model.items) == (*MODELLED_ITEMS, "joy")
    assert model.items["joy"] == ItemResponse({"fight": -1.0}, {}, EVEN_CUT_POINTS)
    assert ResponseModel.from_mapping({}, "f.toml") == HAND_SET_RESPONSES


def test_robot_share_weighs_nothing_by_hand_and_what_a_fit_gives_it() -> None:
    # Hand-set, every item has robot_share at weight 0.0 (so the response fit frees it for each) and no answer
    # depends on it; a fitted item's weight on it moves the latent by weight x share.
    base = Features(0.1, 0.4, 0.05, 0.2, 0.1, 0.0, 0.0, 0.0, 0.0)
    assert all(HAND_SET_RESPONSES.feature_weights(item)["robot_share"] == 0.0 for item in MODELLED_ITEMS)
    for share in (0.0, 0.5, 1.0):
        assert latent_scores(dataclasses.replace(base, robot_share=share)) == latent_scores(base)
    fitted = ResponseModel.from_mapping({"items": {"recognition": {"weights": {"robot_share": 2.0}}}}, "f.toml")
    moved = fitted.latent_scores(dataclasses.replace(base, robot_share=0.75))
    assert moved["recognition"] - fitted.latent_scores(base)["recognition"] == pytest.approx(1.5)


def test_an_old_responses_table_without_robot_share_loads_with_weight_0(tmp_path: Path) -> None:
    # A population file written before robot_share existed (its items' weights name the other features only).
    from study.population_file import load_population_file

    old = {"items": {"recognition": {"weights": {"right_goal_help": 1.35, "robot_alone": 2.58, "fight": 0.88,
                                                 "failures_before": -0.36},
                                     "cut_points": [3.6, 3.75, 3.98, 4.36, 4.85, 5.39]},
                     "collaboration": {"weights": {"belief": 1.2, "fight": -0.4}, "combines": {}}}}
    path = tmp_path / "old.toml"
    path.write_text('[source]\nkind = "hand-set"\ndoc = "a test"\n\n[population]\n\n'
                    + tomli_w.dumps({"responses": old}))
    model = load_population_file(path).responses
    assert model is not None and model == ResponseModel.from_mapping(old, "old.toml")
    assert "robot_share" not in model.items["recognition"].weights
    base = Features(0.1, 0.4, 0.05, 0.2, 0.1, 0.2, 0.0, 0.0, 0.0)
    for share in (0.5, 1.0):
        assert model.latent_scores(dataclasses.replace(base, robot_share=share)) == model.latent_scores(base)


@pytest.mark.parametrize(("table", "message"), [
    ({"bias": 0.5}, "f.toml: responses.bias: expected no such key (unknown key; did you mean bias_sd?)"),
    ({"noise_sd": "0.6"}, "f.toml: responses.noise_sd: expected a number >= 0, got '0.6'"),
    ({"bias_sd": -0.1}, "f.toml: responses.bias_sd: expected a number >= 0, got -0.1"),
    ({"noise_sd": 0}, "f.toml: responses.noise_sd: expected a number > 0"),
    ({"items": []}, "f.toml: responses.items: expected a table, got []"),
    ({"items": {"Trust": {}}}, "f.toml: responses.items.Trust: expected a name of lower-case letters"),
    ({"items": {"frustation": {"cut_points": [3, 4, 4.5, 5, 5.5, 6]}}},
     "f.toml: responses.items.frustation: expected an item of the model (did you mean frustration?)"),
    ({"items": {"trust": {"weights": {"belif": 1.0}}}},
     "f.toml: responses.items.trust.weights.belif: expected a feature of the model (log_time_ratio, "),
    ({"items": {"trust": {"weights": {"belif": 1.0}}}}, "did you mean belief?"),
    ({"items": {"trust": {"weights": {"belief": True}}}},
     "f.toml: responses.items.trust.weights.belief: expected a number, got True"),
    ({"items": {"trust": {"weights": [1.0]}}}, "f.toml: responses.items.trust.weights: expected a table"),
    ({"items": {"trust": {"combines": {"collaboration": 0.2}}}},
     "f.toml: responses.items.trust.combines.collaboration: expected an item defined before this one"),
    ({"items": {"trust": {"cut_points": [1.5, 2.5, 3.5]}}},
     "f.toml: responses.items.trust.cut_points: expected a list of 6 increasing numbers"),
    ({"items": {"trust": {"cut_points": [1.5, 2.5, 3.5, 3.5, 5.5, 6.5]}}}, "these do not increase"),
    ({"items": {"trust": {"cut_points": [1.5, 2.5, "x", 4.5, 5.5, 6.5]}}}, "got [1.5, 2.5, 'x', 4.5, 5.5, 6.5]"),
    ({"items": {"trust": {"cutpoints": [1.5, 2.5, 3.5, 4.5, 5.5, 6.5]}}},
     "f.toml: responses.items.trust.cutpoints: expected no such key (unknown key; did you mean cut_points?)"),
])
def test_a_bad_table_is_refused_in_one_line_naming_the_key(table: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as caught:
        ResponseModel.from_mapping(table, "f.toml")
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)


def test_cut_points_are_where_the_answer_changes() -> None:
    cuts = (3.0, 3.6, 4.2, 4.8, 5.4, 6.6)
    for k, c in enumerate(cuts, start=1):
        assert round(cut_position(c - 1e-9, cuts)) == k and round(cut_position(c + 1e-9, cuts)) == k + 1
    assert all(cut_position(v, EVEN_CUT_POINTS) == v for v in np.linspace(-3.0, 11.0, 57))


def test_raised_cut_points_pile_easy_experiences_up_at_the_scales_end() -> None:
    # Frustration after a calm, quick treatment: latent 4.1 (the stick's effort); the hand-set model's answers
    # spread around the middle, and the first cut point raised to 4.6 (anything not bad is "1", as the paper's
    # people rated shelving 1.6-2.6) puts most of them at 1.
    calm = Features(-0.2, 0.5, 0.0, 0.3, 0.1, 0.1, 0.0, 0.0, 0.3)
    items = dict(HAND_SET_RESPONSES.items)
    items["frustration"] = dataclasses.replace(items["frustration"], cut_points=(4.6, 5.0, 5.4, 5.8, 6.2, 6.6))
    raised = dataclasses.replace(HAND_SET_RESPONSES, items=items)
    questionnaire = _questionnaire([("frustration", False)])

    def ones(model: ResponseModel) -> float:
        answers = [answer_items(latent_scores(calm, model), draw_style(0, f"P{i:03d}", model), questionnaire,
                                "t/x", model)["frustration"] for i in range(300)]
        return float(np.mean(np.array(answers) == 1))

    assert ones(HAND_SET_RESPONSES) < 0.2 < 0.6 < ones(raised)


def test_a_pilot_stores_its_response_model_and_refuses_another(tmp_path: Path) -> None:
    from study.errors import UserError
    from study.pilot import pilot_responses, prepare_pilot
    from study.storage import StudyStore

    db = tmp_path / "pilot.db"
    protocol = Path(__file__).parents[1] / "sweep" / "protocols" / "tiny.toml"
    fitted = _fitted_like()
    assert prepare_pilot(db, protocol, 2, seed=1, responses=fitted) == ["P01", "P02"]
    with StudyStore.open(db, verify=False) as store:
        assert pilot_responses(store) == fitted
    assert prepare_pilot(db, protocol, 3, seed=1, responses=fitted) == ["P01", "P02", "P03"]
    with pytest.raises(UserError, match="started with another response model"):
        prepare_pilot(db, protocol, 3, seed=1)
    other = tmp_path / "other.db"
    prepare_pilot(other, protocol, 1, seed=1)
    with StudyStore.open(other, verify=False) as store:
        assert pilot_responses(store) == HAND_SET_RESPONSES
